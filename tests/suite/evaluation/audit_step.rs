//! The audit's step check: a step too coarse for a stiff law is flagged,
//! and the faithful step the audit picks itself passes.

use tpi::evaluation::audit::{AuditPlant, AuditSettings, ControllerAudit, Starts, StepRule, audit};
use tpi::experiment::Experiment;
use tpi::foundation::compute::{BackendKind, Compute};
use tpi::io::controller::{self, ControllerSpec};

fn target(experiment: Experiment) -> AuditPlant {
    let compute = Compute::new(BackendKind::Flex, experiment.precision);
    AuditPlant::new(experiment, compute)
}

fn spec(text: &str) -> ControllerSpec {
    ControllerSpec::parse(text).unwrap()
}

/// Halving `audit`'s step moves none of its figures by more than 1%.
fn assert_stands_behind(audit: &ControllerAudit) {
    assert!(
        audit.step_check.change() <= 0.01,
        "the step {} still moves the figures by {}: {:?}",
        audit.dt,
        audit.step_check.change(),
        audit.step_check.figures
    );
}

/// The greedy law of `V = 2 q` (the Riccati gain doubled, clipped to the
/// steering's bound), as formulas: a stiff loop, eigenvalues near 80/s.
const STIFF: &str = "formula:min(max(2*(-0.8532538414962847*v_y - 0.3724831416740235*omega_r - 18.348427397545162*phi - 14.173760079140322*y), -0.3490658503988659), 0.3490658503988659); min(max(2*(-1.2909944487358058*(v_x - 10)), -5), 5)";

/// The audit's step check flags the audit's old default for a stiff law
/// (RK4 at T/200 = 0.05 s, outside its stability region there), and the
/// faithful step it picks itself is inside the region and passes.
#[test]
fn the_step_check_flags_a_step_too_coarse_for_a_stiff_law() {
    let target = target(Experiment::load("vehicle").unwrap());
    let stiff = controller::load(&spec(STIFF), &target.experiment, &target.compute).unwrap();
    // 4 s suffice for the coarse step's artefacts to show, and keep it short.
    let mut settings = AuditSettings::defaults(&target.experiment, 4.0);
    settings.dt = 0.05;
    settings.starts = Starts::Drawn { count: 4, seed: 0 };
    settings.ascent.steps = 2;
    settings.amplitudes = vec![0.3];
    let starts = target.starts(&settings.starts).unwrap();
    let given = AuditSettings {
        dt: 0.05,
        step: StepRule::Given,
        ..settings.clone()
    };
    let coarse = audit(&target, &stiff, &given, &starts, &mut |_, _, _| {}).unwrap();
    assert!(
        coarse.step_check.change() > 0.01 && coarse.notes.iter().any(|n| n.starts_with("step:")),
        "0.05 s not flagged: change {}, notes {:?}",
        coarse.step_check.change(),
        coarse.notes
    );
    let faithful = audit(&target, &stiff, &settings, &starts, &mut |_, _, _| {}).unwrap();
    let choice = faithful
        .step_choice
        .expect("the faithful rule chose the step");
    assert!(
        choice.stiffest > 40.0,
        "the law's stiffest mode: {}",
        choice.stiffest
    );
    assert!(
        faithful.dt * choice.stiffest <= 2.785 * 0.9,
        "dt {} outside RK4's region for |lambda| {}",
        faithful.dt,
        choice.stiffest
    );
    assert_stands_behind(&faithful);
}

/// Where the step chosen before the search still moves the figures the
/// search found (the stiff law over 6 s from 8 starts: `sup J` max moves by
/// 2.4% at the pre-check's 0.0121 s, under worst signals the pre-check's
/// rollouts do not play), the audit halves it and runs again: the step it
/// reports is one its own check stands behind.
#[test]
fn the_audit_halves_a_step_its_check_does_not_stand_behind() {
    let target = target(Experiment::load("vehicle").unwrap());
    let stiff = controller::load(&spec(STIFF), &target.experiment, &target.compute).unwrap();
    let mut settings = AuditSettings::defaults(&target.experiment, 6.0);
    settings.starts = Starts::Drawn { count: 8, seed: 0 };
    settings.ascent.steps = 10;
    settings.amplitudes = vec![0.3];
    let starts = target.starts(&settings.starts).unwrap();
    let audited = audit(&target, &stiff, &settings, &starts, &mut |_, _, _| {}).unwrap();
    let halving = format!("so the audit ran again at {} s", audited.dt);
    assert!(
        audited.notes.iter().any(|n| n.ends_with(&halving)),
        "no note of the halving to {} s: {:?}",
        audited.dt,
        audited.notes
    );
    assert_stands_behind(&audited);
}
