//! The tracking evaluation: the reference path, the metrics, and the closed
//! loop of the full vehicle model in the global frame against physics.

use crate::common;

use common::f64_compute;
use tpi::approximator::{LinearMap, Policy};
use tpi::evaluation::tracking::{TrackingSettings, Trajectory, reference, rms, simulate};
use tpi::experiment::Experiment;
use tpi::iteration::closed_loop::Law;
use tpi::problem::plant::{self, Plant};
use tpi::problem::plant::{PlantConfig, VehicleModel};

#[test]
fn the_reference_is_the_periodic_double_lane_change() {
    let rise = (3.5f64 / 40.0).atan();
    let cases = [
        (0.0, 0.0, 0.0),
        (49.9, 0.0, 0.0),
        (70.0, 1.75, rise),
        (100.0, 3.5, 0.0),
        (160.0, 1.75, -rise),
        (190.0, 0.0, 0.0),
        (270.0, 1.75, rise),  // the next period
        (-130.0, 1.75, rise), // and before the start
        (2000.0 + 100.0, 3.5, 0.0),
    ];
    for (x, y, phi) in cases {
        let (y_ref, phi_ref) = reference(x);
        assert!(
            (y_ref - y).abs() < 1e-12 && (phi_ref - phi).abs() < 1e-12,
            "X = {x}: ({y_ref}, {phi_ref}) vs ({y}, {phi})"
        );
    }
}

#[test]
fn the_metrics_are_rms_errors() {
    let n = 1000;
    let t = Trajectory {
        time: (0..n).map(|i| i as f64).collect(),
        y: vec![0.5; n],
        y_ref: vec![0.0; n],
        psi: (0..n)
            .map(|i| 0.02 * (2.0 * std::f64::consts::PI * i as f64 / 100.0).sin())
            .collect(),
        phi_ref: vec![0.0; n],
        ..Default::default()
    };
    assert!((t.i_y() - 0.5).abs() < 1e-12);
    // A sine of amplitude a over whole periods has RMS a / sqrt(2).
    assert!((t.i_phi_degrees() - (0.02 / 2f64.sqrt()).to_degrees()).abs() < 1e-9);
    assert!((rms([3.0, 4.0].into_iter()) - (12.5f64).sqrt()).abs() < 1e-12);
}

fn full_vehicle() -> Box<dyn Plant> {
    let mut experiment = Experiment::load("vehicle").unwrap();
    let PlantConfig::Vehicle(v) = &mut experiment.plant else {
        unreachable!()
    };
    v.model = VehicleModel::Full;
    plant::build(&experiment.plant, &f64_compute())
}

fn zero_policy() -> Law {
    Law::Policy(Policy::Linear(LinearMap::zeros(5, 2, &f64_compute())))
}

#[test]
fn no_control_and_no_slope_keep_the_vehicle_straight() {
    let settings = TrackingSettings {
        duration: 5.0,
        ..Default::default()
    };
    let t = simulate(
        full_vehicle().as_ref(),
        &zero_policy(),
        &[0.0],
        settings,
        &f64_compute(),
    )
    .pop()
    .unwrap();
    assert!(t.stopped_at.is_none());
    assert!(
        t.y.iter().chain(&t.psi).all(|v| *v == 0.0),
        "Y or psi moved"
    );
    let end = *t.x.last().unwrap();
    assert!((end - 50.0).abs() < 1e-9, "X after 5 s at 10 m/s: {end}");
}

#[test]
fn a_side_slope_pushes_an_uncontrolled_vehicle_downhill() {
    // At the start the tyres carry no force, so the lateral acceleration is
    // g sin(beta): Y(t) ~ g sin(beta) t^2 / 2 for small t, to the side the slope falls.
    let settings = TrackingSettings {
        duration: 0.02,
        ..Default::default()
    };
    let beta = 5f64.to_radians();
    let runs = simulate(
        full_vehicle().as_ref(),
        &zero_policy(),
        &[beta, -beta],
        settings,
        &f64_compute(),
    );
    let expected = 9.81 * beta.sin() * 0.02 * 0.02 / 2.0;
    let (up, down) = (*runs[0].y.last().unwrap(), *runs[1].y.last().unwrap());
    assert!(
        (up - expected).abs() < 0.1 * expected,
        "Y after 0.02 s: {up} vs {expected}"
    );
    assert!(
        (down + up).abs() < 1e-12,
        "the opposite slope pushes the other way: {down} vs {up}"
    );
}
