//! A plant implemented in Rust outside the crate (`PlantConfig::Library`):
//! it trains exactly as the same plant built from a file, and a file that
//! only names one is a clear error.

use crate::common;

use common::{assert_input_error, scratch, tpi};
use tpi::approximator::Approximator;
use tpi::experiment::Experiment;
use tpi::foundation::error::Error;
use tpi::problem::plant::{self, LibraryPlantConfig, PlantConfig};
use tpi::trainer::Trainer;

/// The linear weights after a run.
fn trained(experiment: &Experiment) -> (Vec<f64>, Vec<f64>) {
    let mut trainer = Trainer::new(experiment).unwrap();
    trainer
        .run(experiment.iterations, None, None, &mut ())
        .unwrap();
    (
        trainer
            .policy()
            .expect("a policy network")
            .linear_weights()
            .unwrap(),
        trainer.disturbance().unwrap().linear_weights().unwrap(),
    )
}

#[test]
fn a_library_plant_trains_as_the_same_plant_from_a_file() {
    let mut file = Experiment::load("aircraft").unwrap();
    file.iterations = 1000;
    let mut library = file.clone();
    let config = file.plant.clone();
    library.plant = PlantConfig::Library(LibraryPlantConfig::new(move |compute| {
        plant::build(&config, compute)
    }));
    library.check("test").unwrap();
    let PlantConfig::Library(attached) = &library.plant else {
        unreachable!()
    };
    assert_eq!(attached.states, ["alpha", "q", "delta_e"]);
    assert_eq!(trained(&library), trained(&file), "the same bits");
    // Run folders record it by name.
    assert!(library.to_toml().contains("kind = \"library\""));
}

#[test]
fn a_library_plant_named_in_a_file_is_a_clear_error() {
    let text = include_str!("../../experiments/aircraft.toml");
    let start = text.find("[plant]").unwrap();
    let end = text.find("[state_set]").unwrap();
    let library = format!(
        "{}[plant]\nkind = \"library\"\nstates = [\"a\", \"b\", \"c\"]\ncontrols = [\"u\"]\ndisturbances = [\"w\"]\n\n{}",
        &text[..start],
        &text[end..]
    );
    match Experiment::from_toml(&library, "library.toml") {
        Err(Error::Input(m)) => assert!(
            m.contains("library.toml: field `plant.kind`")
                && m.contains("cannot build it from a file"),
            "{m}"
        ),
        other => panic!("expected an input error, got {:?}", other.map(|e| e.name)),
    }
    let dir = scratch("library");
    let path = dir.join("library.toml");
    std::fs::write(&path, &library).unwrap();
    let out = dir.join("run");
    assert_input_error(
        &tpi(&[
            "train",
            "-e",
            path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]),
        &["library.toml", "plant.kind", "examples/pendulum.rs"],
    );
    assert!(!out.exists());
}
