//! Sweeps through the binary as a user runs them: the points of crossed and
//! zipped axes, an interrupted sweep's point resumed from its checkpoint
//! (not run again) to the same `sweep.csv` as an uninterrupted sweep, the
//! Slurm script's and the list's commands run locally, the Slurm script's
//! time and memory, and bad sweep files as one-line errors.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{assert_input_error, interrupt, ok, scratch, tpi, wait_for};
use tpi::app::sweep::Sweep;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// `sweep.csv` without its timing columns (wall clock, not the training's numbers).
fn trained_numbers(folder: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(folder.join("sweep.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !tpi::app::sweep::collect::TIMING.contains(&header[i]))
        .collect();
    text.lines()
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| cells[i]).collect::<Vec<_>>().join(",")
        })
        .collect()
}

/// The rows of a run's `metrics.csv` up to iteration `last`, timings and all.
fn rows_up_to(run: &Path, last: usize) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    text.lines()
        .skip(1)
        .filter(|l| l.split(',').next().unwrap().parse::<usize>().unwrap() <= last)
        .map(str::to_string)
        .collect()
}

#[test]
fn crossed_axes_give_every_combination_and_zipped_ones_go_together() {
    let dir = scratch("sweep-plan");
    let file = write(
        &dir,
        "plan.toml",
        "experiment = \"aircraft\"\n[set]\niterations = 7\n\
         [axes]\nseed = [3, 4]\nlr_policy = [0.5, 1.0]\n\
         [zip]\ngamma = [5.0, 6.0]\n\"optimizer.lr_disturbance\" = [0.25, 0.75]\n",
    );
    let sweep = Sweep::load(&file).unwrap();
    assert_eq!(
        sweep.axes,
        ["lr_policy", "seed", "gamma", "optimizer.lr_disturbance"]
    );
    assert_eq!(sweep.points.len(), 8);
    let mut seen = Vec::new();
    for p in &sweep.points {
        let e = &p.experiment;
        assert_eq!(e.iterations, 7, "[set] reaches every point");
        let gamma = match &e.plant {
            tpi::problem::plant::PlantConfig::Linear(l) => l.gamma,
            _ => unreachable!(),
        };
        // Zipped: gamma 5 always with 0.25, 6 with 0.75.
        let pair = (gamma, e.optimizer.lr_disturbance);
        assert!(pair == (5.0, 0.25) || pair == (6.0, 0.75), "{pair:?}");
        seen.push((e.optimizer.lr_policy.to_bits(), e.seed, gamma.to_bits()));
    }
    seen.sort();
    seen.dedup();
    assert_eq!(seen.len(), 8, "every combination once");
    // The last axis varies fastest; the zipped rows within each combination.
    let first: Vec<(f64, u64, f64)> = sweep.points[..4]
        .iter()
        .map(|p| {
            (
                p.experiment.optimizer.lr_policy,
                p.experiment.seed,
                p.experiment.optimizer.lr_disturbance,
            )
        })
        .collect();
    assert_eq!(
        first,
        [
            (0.5, 3, 0.25),
            (0.5, 3, 0.75),
            (0.5, 4, 0.25),
            (0.5, 4, 0.75)
        ]
    );
    assert_eq!(
        sweep.points[1].name(),
        "lr_policy-0.5_seed-3_gamma-6.0_optimizer.lr_disturbance-0.75"
    );
    // The list: one command per point, naming it.
    let out = dir.join("out");
    let list = ok(&[
        "sweep",
        "plan",
        s(&file),
        "--emit",
        "list",
        "--out",
        s(&out),
    ]);
    let lines: Vec<&str> = list.lines().collect();
    assert_eq!(lines.len(), 8);
    for (i, line) in lines.iter().enumerate() {
        assert!(
            line.contains(&format!("sweep point {} {i} --out {}", s(&file), s(&out))),
            "{line}"
        );
    }
}

#[test]
fn an_interrupted_sweep_resumes_its_point_from_the_checkpoint_to_the_uninterrupted_numbers() {
    let dir = scratch("sweep-resume");
    let file = write(
        &dir,
        "resume.toml",
        "experiment = \"aircraft\"\n[set]\niterations = 3000\ncheckpoint_every = 100\n\
         [axes]\nseed = [0, 1, 2]\n",
    );
    let (straight, split) = (dir.join("straight"), dir.join("split"));
    ok(&[
        "sweep",
        "run",
        s(&file),
        "--out",
        s(&straight),
        "--jobs",
        "2",
    ]);
    // One point at a time; Ctrl-C (to this process alone: the sweep passes
    // it on) once the first has finished.
    let child = Command::new(env!("CARGO_BIN_EXE_tpi"))
        .args(["sweep", "run", s(&file), "--out", s(&split), "--jobs", "1"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let first = split.join("seed-0").join("point.json");
    let second = split.join("seed-1").join("metrics.csv");
    wait_for("the first point finished, the second under way", || {
        first.is_file() && std::fs::metadata(&second).is_ok_and(|m| m.len() > 20_000)
    });
    interrupt(&child);
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(130), "{stderr}");
    assert!(
        first.is_file() && !split.join("seed-2").join("point.json").is_file(),
        "{stderr}"
    );
    let interrupted = split.join("seed-1");
    let at = tpi::trainer::checkpoint::list(&interrupted)
        .unwrap()
        .last()
        .map(|(k, _)| *k)
        .expect("the interrupted point keeps a checkpoint");
    let before = rows_up_to(&interrupted, at);
    assert_eq!(before.len(), at, "a row per iteration up to the checkpoint");
    let again = ok(&["sweep", "run", s(&file), "--out", s(&split), "--jobs", "2"]);
    assert!(again.contains("1 before"), "{again}");
    // Resumed, not restarted: the iterations up to the checkpoint were not
    // run again (their rows keep the first process's timings), and the
    // point went on to the end.
    assert_eq!(
        rows_up_to(&interrupted, at),
        before,
        "the interrupted point ran its first {at} iterations again instead of resuming from its checkpoint"
    );
    assert_eq!(rows_up_to(&interrupted, usize::MAX).len(), 3000);
    let table = ok(&[
        "sweep",
        "collect",
        s(&straight),
        "--figure",
        "theta_rel_error:seed",
    ]);
    assert!(table.contains("theta_rel_error"), "{table}");
    assert!(straight.join("theta_rel_error-vs-seed.png").is_file());
    ok(&["sweep", "collect", s(&split)]);
    let (a, b) = (trained_numbers(&straight), trained_numbers(&split));
    assert_eq!(a.len(), 4, "a header and three points");
    assert_eq!(a, b, "the resumed sweep's numbers differ");
}

#[test]
fn the_slurm_scripts_task_i_and_the_lists_line_i_run_point_i() {
    let dir = scratch("sweep-slurm");
    let file = write(
        &dir,
        "slurm.toml",
        "experiment = \"aircraft\"\nfolders = \"runs/s{seed}\"\n[set]\niterations = 20\n[axes]\nseed = [5, 6, 7]\n",
    );
    let out = dir.join("out");
    let script = ok(&[
        "sweep",
        "plan",
        s(&file),
        "--emit",
        "slurm",
        "--out",
        s(&out),
        "--threads",
        "1",
    ]);
    assert!(script.contains("#SBATCH --array=0-2"), "{script}");
    assert!(script.contains("#SBATCH --cpus-per-task=1"), "{script}");
    let path = write(&dir, "job.sh", &script);
    let run = |i: usize| {
        let status = Command::new("bash")
            .arg(&path)
            .env("SLURM_ARRAY_TASK_ID", i.to_string())
            .status()
            .unwrap();
        assert!(status.success());
    };
    run(2);
    let done = |seed: u64| {
        out.join(format!("runs/s{seed}"))
            .join("point.json")
            .is_file()
    };
    assert!(done(7) && !done(5) && !done(6), "task 2 runs point 2 alone");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("runs/s7/point.json")).unwrap())
            .unwrap();
    assert_eq!(record["index"], 2);
    let summary = std::fs::read_to_string(out.join("runs/s7/summary.json")).unwrap();
    assert!(summary.contains("\"seed\": 7"), "{summary}");
    // A second call of a finished task does nothing.
    run(2);
    // The list's line 0 runs point 0.
    let list = ok(&[
        "sweep",
        "plan",
        s(&file),
        "--emit",
        "list",
        "--out",
        s(&out),
    ]);
    let line = list.lines().next().unwrap();
    assert!(
        Command::new("bash")
            .args(["-c", line])
            .status()
            .unwrap()
            .success()
    );
    assert!(done(5) && !done(6));
    let rows = ok(&["sweep", "collect", s(&out)]);
    assert!(rows.contains("all (2 points)"), "{rows}");
}

/// The `#SBATCH` line `key`'s value in `script`.
fn sbatch<'a>(script: &'a str, key: &str) -> &'a str {
    let prefix = format!("#SBATCH --{key}=");
    let line = script.lines().find(|l| l.starts_with(&prefix));
    line.unwrap_or_else(|| panic!("no {prefix} in {script}"))[prefix.len()..].trim()
}

/// `HH:MM:SS` or `D-HH:MM:SS` in seconds.
fn slurm_seconds(time: &str) -> u64 {
    let (days, clock) = time.split_once('-').unwrap_or(("0", time));
    let hms: Vec<u64> = clock.split(':').map(|v| v.parse().unwrap()).collect();
    assert_eq!(hms.len(), 3, "{time}");
    days.parse::<u64>().unwrap() * 86_400 + hms[0] * 3600 + hms[1] * 60 + hms[2]
}

#[test]
fn the_slurm_script_asks_for_the_estimated_time_and_memory() {
    let dir = scratch("sweep-resources");
    let sweep = |iterations: usize| {
        write(
            &dir,
            &format!("vehicle-{iterations}.toml"),
            &format!(
                "experiment = \"vehicle-network\"\n[set]\niterations = {iterations}\nagents = 65536\n[axes]\nseed = [0, 1]\n"
            ),
        )
    };
    let plan = |file: &Path, extra: &[&str]| {
        let out = dir.join("out");
        let mut args = vec![
            "sweep",
            "plan",
            s(file),
            "--emit",
            "slurm",
            "--out",
            s(&out),
        ];
        args.extend_from_slice(extra);
        ok(&args)
    };
    let long = sweep(5000);
    let script = plan(&long, &[]);
    // The memory: the largest point's estimate (docs/design.md, "The memory estimate")
    // with half again as margin, in MiB.
    let experiment = &Sweep::load(&long).unwrap().points[0].experiment;
    let estimate = tpi::trainer::memory::estimate(experiment).bytes;
    let mib = (1.5 * estimate / (1024.0 * 1024.0)).ceil() as u64;
    assert_eq!(sbatch(&script, "mem"), format!("{mib}M"), "{script}");
    assert!(mib > 4096, "65536 vehicle agents need GiBs: {mib} MiB");
    // The time: above what this machine measured (22 ms per paper-scale
    // iteration on two cores, docs/performance.md, at 64 times the agents),
    // longer for more iterations, shorter on more threads.
    let time = slurm_seconds(sbatch(&script, "time"));
    assert!(time as f64 > 5000.0 * 64.0 * 0.022, "{time} s");
    assert!(time > slurm_seconds(sbatch(&plan(&sweep(500), &[]), "time")));
    let wide = plan(&long, &["--threads", "8"]);
    assert!(slurm_seconds(sbatch(&wide, "time")) < time);
    assert_eq!(sbatch(&wide, "cpus-per-task"), "8");
    // Both given.
    let given = plan(&long, &["--time", "1-12:00:00", "--mem", "64G"]);
    assert_eq!(sbatch(&given, "time"), "1-12:00:00");
    assert_eq!(sbatch(&given, "mem"), "64G");
    for (flag, value) in [("--time", "soon"), ("--time", "1:2:3:4"), ("--mem", "lots")] {
        let out = dir.join("out");
        let args = [
            "sweep",
            "plan",
            s(&long),
            "--emit",
            "slurm",
            "--out",
            s(&out),
            flag,
            value,
        ];
        assert_input_error(&tpi(&args), &[flag, value]);
    }
}

#[test]
fn bad_sweep_files_are_one_line_errors_that_run_nothing() {
    let dir = scratch("sweep-bad");
    let cases: [(&str, &[&str]); 9] = [
        (
            "experiment = \"aircraft\"\n[axes]\nsed = [0, 1]\n",
            &["point 0", "sed"],
        ),
        (
            "experiment = \"aircraft\"\n[axes]\nseed = []\n",
            &["[axes]", "`seed`", "empty"],
        ),
        (
            "experiment = \"aircraft\"\n[axes]\nseed = 3\n",
            &["`seed` = 3", "a list"],
        ),
        (
            "experiment = \"aircraft\"\n[axes]\nlr_policy = [1.0]\n[zip]\n\"optimizer.lr_policy\" = [2.0]\n",
            &["optimizer.lr_policy", "[axes]", "once"],
        ),
        (
            "experiment = \"aircraft\"\n[zip]\nseed = [0, 1]\ngamma = [5.0]\n",
            &["[zip]", "equal lengths"],
        ),
        (
            "experiment = \"no-such\"\n[axes]\nseed = [0]\n",
            &["field `experiment`", "no-such"],
        ),
        (
            "experiment = \"aircraft\"\n[axes]\nseed = [\"a\"]\n",
            &["point 0", "seed"],
        ),
        (
            "experiment = \"aircraft\"\nfolders = \"{gamma}\"\n[axes]\nseed = [0]\n",
            &["field `folders`", "{gamma}", "not an axis"],
        ),
        (
            "experiment = \"aircraft\"\n[axes]\nseed = [0]\n[after]\neval = [1.0]\n",
            &["[after]", "vehicle"],
        ),
    ];
    for (i, (text, needles)) in cases.iter().enumerate() {
        let file = write(&dir, &format!("bad{i}.toml"), text);
        let out = dir.join(format!("out{i}"));
        assert_input_error(&tpi(&["sweep", "run", s(&file), "--out", s(&out)]), needles);
        assert!(!out.exists(), "case {i} made a folder");
    }
    let file = write(
        &dir,
        "good.toml",
        "experiment = \"aircraft\"\n[axes]\nseed = [0]\n",
    );
    assert_input_error(
        &tpi(&["sweep", "point", s(&file), "3", "--out", s(&dir.join("o"))]),
        &["no point 3", "has 1"],
    );
    assert_input_error(
        &tpi(&["sweep", "collect", s(&dir.join("nothing"))]),
        &["no such sweep folder"],
    );
}

/// The sweep files shipped in `experiments/sweeps/` still load, every point built.
#[test]
fn the_shipped_sweep_files_load() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/sweeps");
    let mut count = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let sweep = Sweep::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        // The smallest shipped study is one configuration at three seeds
        // (blend-study-h.toml, a row beside blend-study.toml's).
        assert!(sweep.points.len() >= 3, "{}", path.display());
        count += 1;
    }
    assert!(count >= 2);
}

/// `[after]` on a small vehicle: the tracking at a slope, over a range, and
/// the audit reach `point.json` and `sweep.csv`, and they equal what
/// `tpi eval` measures on the same run.
#[test]
fn a_vehicle_sweeps_evaluations_are_collected() {
    let dir = scratch("sweep-after");
    let vehicle = include_str!("../../../experiments/vehicle.toml")
        .replace("hidden = [256, 256, 256]", "hidden = [8, 8]")
        .replace("agents = 512 ", "agents = 16 ");
    write(&dir, "small.toml", &vehicle);
    let file = write(
        &dir,
        "after.toml",
        "experiment = \"small.toml\"\n[set]\niterations = 20\n[axes]\nseed = [0, 1]\n\
         [after]\neval = [1.0]\nrobustness = \"-2:2:2\"\naudit = { starts = 2, steps = 2, horizon = 2 }\n",
    );
    let out = dir.join("out");
    ok(&["sweep", "run", s(&file), "--out", s(&out), "--jobs", "2"]);
    ok(&["sweep", "collect", s(&out)]);
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    for column in [
        "i_phi_1deg",
        "i_y_1deg",
        "robust_max_i_y",
        "robust_off_road",
        "audit_sup_j_mean",
    ] {
        assert!(header.contains(&column), "{column} missing: {header:?}");
    }
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("seed-1/point.json")).unwrap())
            .unwrap();
    let i_y = record["evaluations"]["eval"][0][2].as_f64().unwrap();
    let elsewhere = dir.join("eval");
    let eval = ok(&[
        "eval",
        "--checkpoint",
        s(&out.join("seed-1")),
        "--slope-deg",
        "1",
        "--json",
        "--out",
        s(&elsewhere),
    ]);
    let eval: serde_json::Value = serde_json::from_str(&eval).unwrap();
    assert_eq!(eval["i_y_m"].as_f64(), Some(i_y), "{eval}");
    let worst = record["evaluations"]["robustness"]["max_i_y"]
        .as_f64()
        .unwrap();
    assert!(
        worst >= i_y * 0.5 && worst.is_finite(),
        "{worst} against {i_y}"
    );
}
