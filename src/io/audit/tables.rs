//! An audit's tables (`audit.md`, the terminal, `tpi reproduce`'s seeds)
//! and its CSV.

use std::fmt::Write as _;

use super::header::AuditHeader;
use crate::evaluation::audit::{ControllerAudit, GainAudit, StartAudit};

fn number(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.5}")
    } else if v > 0.0 {
        "inf".into()
    } else {
        "nan".into()
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), number)
}

/// The tables: worst-case cost, then the gains, then the notes.
pub fn table(header: &AuditHeader, audits: &[ControllerAudit]) -> String {
    let mut out = format!("{}\n\n", header.summary);
    out.push_str(
        "Worst-case cost over the starts (means; sup J found by gradient ascent on w):\n\n",
    );
    out.push_str("| controller | J(w=0) | J(trained w) | sup J | sup J max | V(x0) | V*(x0) | excess mean / max | unbounded | left the state set |\n|---|---|---|---|---|---|---|---|---|---|\n");
    for a in audits {
        let mean = |f: &dyn Fn(&crate::evaluation::audit::StartAudit) -> Option<f64>| {
            let v: Vec<f64> = a.starts.iter().filter_map(f).collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        let (worst_mean, worst_max, unbounded) = a.worst_cost();
        let excess = a.excess().map_or(String::new(), |(m, x)| {
            format!("{:+.2}% / {:+.2}%", 100.0 * m, 100.0 * x)
        });
        let left = a.starts.iter().filter(|s| s.left_state_set).count();
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {}/{} | {}/{} |",
            a.label,
            opt(mean(&|s| Some(s.j_zero))),
            opt(mean(&|s| s.j_trained_disturbance)),
            number(worst_mean),
            number(worst_max),
            opt(mean(&|s| s.v_trained)),
            opt(mean(&|s| s.v_star)),
            excess,
            unbounded,
            a.starts.len(),
            left,
            a.starts.len()
        );
    }
    if audits.iter().any(|a| !a.gains.is_empty()) {
        let _ = write!(
            out,
            "\nAttained L2 gain g(r) from the operating point (gamma = {}; g at T, then extrapolated in T; * = exceeds gamma):\n\n| controller |",
            header.gamma
        );
        let amplitudes: Vec<f64> = audits[0].gains.iter().map(|g| g.amplitude).collect();
        for r in &amplitudes {
            let _ = write!(out, " r = {r:.4} |");
        }
        out.push_str(" loop norm | int c dt at x_e, w = 0 |\n|---|");
        for _ in 0..=amplitudes.len() + 1 {
            out.push_str("---|");
        }
        out.push('\n');
        for a in audits {
            let _ = write!(out, "| {} |", a.label);
            for g in &a.gains {
                let mark = if g.below_gamma { "" } else { " *" };
                let ext = g
                    .gain_extrapolated
                    .map_or(String::new(), |e| format!(" ({})", number(e)));
                let _ = write!(out, " {}{ext}{mark} |", number(g.gain));
            }
            let norm = a
                .norm
                .as_ref()
                .map_or("unstable or not linearisable".into(), |n| {
                    format!(
                        "{} ({})",
                        number(n.value),
                        if n.exact { "exact" } else { "linearised" }
                    )
                });
            let _ = writeln!(out, " {norm} | {} |", number(a.cost_at_rest));
        }
    }
    out.push('\n');
    for a in audits {
        let stiffest = a.step_choice.map_or(String::new(), |c| {
            format!(" (its loop's |lambda| up to {:.1}/s)", c.stiffest)
        });
        let _ = writeln!(
            out,
            "{}: {} ascent steps in {:.1} s; dt = {} s{stiffest}, halving it moves the figures by {:.2}%",
            a.label,
            a.evaluations,
            a.seconds,
            a.dt,
            100.0 * a.step_check.change()
        );
    }
    // One line per note, each of them one kind of finding.
    let notes: Vec<String> = audits
        .iter()
        .flat_map(|a| a.notes.iter().map(move |n| format!("- {}: {n}", a.label)))
        .collect();
    if !notes.is_empty() {
        let _ = writeln!(out, "\nNotes:\n{}", notes.join("\n"));
    }
    out
}

/// The columns of `audit.csv`, in order; [`start_row`] and [`gain_row`]
/// fill one value per column.
const CSV_COLUMNS: [&str; 16] = [
    "controller",
    "kind",
    "index",
    "state_or_amplitude",
    "j_zero",
    "j_trained_disturbance",
    "j_worst",
    "j_worst_half_horizon",
    "v_trained",
    "v_star",
    "gain",
    "gain_half_horizon",
    "gain_extrapolated",
    "energy",
    "search",
    "flag",
];

/// A start's row: its costs and values, no gain.
fn start_row(label: &str, i: usize, s: &StartAudit) -> [String; 16] {
    let state: Vec<String> = s.state.iter().map(|v| v.to_string()).collect();
    let flag = if s.left_state_set {
        "left_state_set"
    } else {
        ""
    };
    [
        label.to_string(),
        "start".into(),
        i.to_string(),
        format!("\"{}\"", state.join(" ")),
        number(s.j_zero),
        opt(s.j_trained_disturbance),
        number(s.j_worst),
        opt(s.j_worst_half_horizon),
        opt(s.v_trained),
        opt(s.v_star),
        String::new(),
        String::new(),
        String::new(),
        String::new(),
        s.search.to_string(),
        flag.into(),
    ]
}

/// An amplitude's row: its gain, no cost.
fn gain_row(label: &str, i: usize, g: &GainAudit) -> [String; 16] {
    let flag = if g.below_gamma {
        "below_gamma"
    } else {
        "exceeds_gamma"
    };
    [
        label.to_string(),
        "gain".into(),
        i.to_string(),
        g.amplitude.to_string(),
        String::new(),
        String::new(),
        String::new(),
        String::new(),
        String::new(),
        String::new(),
        number(g.gain),
        opt(g.gain_half_horizon),
        opt(g.gain_extrapolated),
        number(g.energy),
        g.search.to_string(),
        flag.into(),
    ]
}

/// `audit.csv`: a row per start and per amplitude of each controller.
pub fn csv(audits: &[ControllerAudit]) -> String {
    let mut out = format!("{}\n", CSV_COLUMNS.join(","));
    for a in audits {
        let starts = a
            .starts
            .iter()
            .enumerate()
            .map(|(i, s)| start_row(&a.label, i, s));
        let gains = a
            .gains
            .iter()
            .enumerate()
            .map(|(i, g)| gain_row(&a.label, i, g));
        for row in starts.chain(gains) {
            let _ = writeln!(out, "{}", row.join(","));
        }
    }
    out
}

/// Per seed and controller: the mean and largest `sup J` and the gain at
/// each amplitude (extrapolated in T), as markdown.
pub fn seeds_table(seeds: &[u64], audits: &[Vec<ControllerAudit>]) -> String {
    let Some(first) = audits.first().and_then(|a| a.first()) else {
        return String::new();
    };
    let mut out = String::from(
        "\n## Audit per seed (worst-case cost from the starts; gain g(r), extrapolated in T; * exceeds gamma)\n\n| seed | controller | sup J mean | sup J max | unbounded | left the state set |",
    );
    for g in &first.gains {
        let _ = write!(out, " g(r = {:.4}) |", g.amplitude);
    }
    out.push_str(" int c dt at x_e |\n|---|---|---|---|---|---|");
    for _ in 0..=first.gains.len() {
        out.push_str("---|");
    }
    out.push('\n');
    for (seed, seed_audits) in seeds.iter().zip(audits) {
        for a in seed_audits {
            let (mean, max, unbounded) = a.worst_cost();
            let left = a.starts.iter().filter(|s| s.left_state_set).count();
            let _ = write!(
                out,
                "| {seed} | {} | {} | {} | {unbounded} | {left} |",
                a.label,
                number(mean),
                number(max)
            );
            for g in &a.gains {
                let mark = if g.below_gamma { "" } else { " *" };
                let _ = write!(
                    out,
                    " {}{mark} |",
                    number(g.gain_extrapolated.unwrap_or(g.gain))
                );
            }
            let _ = writeln!(out, " {} |", number(a.cost_at_rest));
        }
    }
    out
}
