//! Whole TPI runs: convergence to the game Riccati answer, reproducibility,
//! the state set's bounds, the schedule, divergence and the memory check.

use tpi::approximator::Approximator;
use tpi::evaluation::compare_with_gare;
use tpi::experiment::Experiment;
use tpi::foundation::error::Error;
use tpi::iteration::optimizer::{Network, Schedule};
use tpi::problem::plant::PlantConfig;
use tpi::trainer::Trainer;

fn train(experiment: &Experiment) -> Trainer {
    let mut trainer = Trainer::new(experiment).expect("a valid experiment");
    trainer
        .run(experiment.iterations, None, None, &mut ())
        .expect("training stays finite");
    trainer
}

fn theta_error(experiment: &Experiment, trainer: &Trainer) -> f64 {
    let PlantConfig::Linear(plant) = &experiment.plant else {
        panic!("a linear plant")
    };
    let theta = trainer
        .policy()
        .expect("a policy network")
        .linear_weights()
        .unwrap();
    let eta = trainer.disturbance().unwrap().linear_weights().unwrap();
    compare_with_gare(plant, &theta, &eta)
        .unwrap()
        .theta_rel_error
}

#[test]
fn aircraft_converges_to_the_game_riccati_gains() {
    // The paper's settings; 0.5% is well above the stochastic floor (~0.05-0.25%).
    let experiment = Experiment::load("aircraft").unwrap();
    let trainer = train(&experiment);
    let error = theta_error(&experiment, &trainer);
    assert!(
        error < 0.005,
        "relative error of theta {:.4}%",
        100.0 * error
    );
}

#[test]
fn the_decay_schedule_reaches_a_hundredth_of_a_percent() {
    let experiment = Experiment::load("aircraft-decay").unwrap();
    let trainer = train(&experiment);
    let error = theta_error(&experiment, &trainer);
    assert!(
        error < 1e-4,
        "relative error of theta {:.5}%",
        100.0 * error
    );
}

#[test]
fn the_same_seed_gives_the_same_weights_and_another_seed_does_not() {
    let mut experiment = Experiment::load("aircraft").unwrap();
    experiment.iterations = 300;
    let weights = |e: &Experiment| {
        let t = train(e);
        [
            t.value().linear_weights(),
            t.policy().expect("a policy network").linear_weights(),
            t.disturbance().unwrap().linear_weights(),
        ]
    };
    let first = weights(&experiment);
    assert_eq!(first, weights(&experiment));
    experiment.seed += 1;
    assert_ne!(first, weights(&experiment));
}

#[test]
fn agents_stay_inside_the_bounds_after_resets() {
    let mut experiment = Experiment::load("aircraft").unwrap();
    // Tight bounds so agents leave them often.
    experiment.state_set.lower = vec![-0.15; 3];
    experiment.state_set.upper = vec![0.15; 3];
    experiment.state_set.episode_length = [5, 20];
    experiment.check("test").unwrap();
    let mut trainer = Trainer::new(&experiment).expect("a valid experiment");
    let (lower, upper) = (
        experiment.state_set.lower.clone(),
        experiment.state_set.upper.clone(),
    );
    let mut resets = 0;
    for _ in 0..200 {
        resets += trainer.iterate().unwrap().resets;
        let states = trainer.state_set().to_host();
        for x in states.chunks(3) {
            for i in 0..3 {
                assert!(
                    x[i] >= lower[i] && x[i] <= upper[i],
                    "state {x:?} outside the bounds"
                );
            }
        }
    }
    // Every agent's episode ends within 20 steps, so at least 200/20 resets per agent.
    assert!(
        resets >= 10 * experiment.state_set.agents,
        "only {resets} resets"
    );
}

#[test]
fn schedules_scale_only_their_networks() {
    let exponential = Schedule::Exponential {
        decay: 0.5,
        start: 2,
        networks: vec![Network::Value],
    };
    assert_eq!(exponential.factor(Network::Value, 0), 1.0);
    assert_eq!(exponential.factor(Network::Value, 2), 1.0);
    assert_eq!(exponential.factor(Network::Value, 4), 0.25);
    assert_eq!(exponential.factor(Network::Policy, 4), 1.0);
    let step = Schedule::Step {
        every: 10,
        factor: 0.1,
        networks: vec![Network::Policy, Network::Disturbance],
    };
    assert_eq!(step.factor(Network::Policy, 9), 1.0);
    assert!((step.factor(Network::Disturbance, 25) - 0.01).abs() < 1e-15);
    assert_eq!(step.factor(Network::Value, 25), 1.0);
}

#[test]
fn a_diverging_run_stops_with_the_iteration_and_phase() {
    let mut experiment = Experiment::load("aircraft").unwrap();
    experiment.optimizer.lr_value = 1e6;
    experiment.optimizer.lr_policy = 1e6;
    let mut trainer = Trainer::new(&experiment).expect("a valid experiment");
    let error = (0..100)
        .find_map(|_| trainer.iterate().err())
        .expect("the run diverges");
    let Error::Diverged(message) = &error else {
        panic!("not a divergence: {error:?}")
    };
    assert!(
        message.starts_with("iteration ") && message.contains("phase"),
        "{message}"
    );
}

#[test]
fn the_memory_check_refuses_just_above_the_estimate_and_says_what_fits() {
    use tpi::trainer::memory;
    let mut experiment = tpi::experiment::Experiment::load("vehicle").unwrap();
    let need = memory::estimate(&experiment);
    assert!(need.bytes > need.per_agent * 512.0);
    memory::check(&experiment, Some(need.bytes)).unwrap();
    let message = memory::check(&experiment, Some(need.bytes - 1.0))
        .unwrap_err()
        .to_string();
    assert!(message.contains("about 511 agents fit"), "{message}");
    // Twice the agents need twice the per-agent part.
    experiment.state_set.agents *= 2;
    let twice = memory::estimate(&experiment);
    assert_eq!(twice.per_agent, need.per_agent);
    assert!((twice.bytes - need.bytes - 512.0 * need.per_agent).abs() < 1.0);
}

/// The averaged gains, followed alongside the run: the tail average is the
/// mean of the last iterates, the EMA their bias-corrected exponential mean,
/// and neither changes the trained iterate.
#[test]
fn iterate_averages_are_the_means_of_the_iterates_and_leave_training_alone() {
    use tpi::iteration::optimizer::Average;
    let mut experiment = Experiment::load("aircraft").unwrap();
    experiment.iterations = 300;
    experiment.optimizer.average = None;
    let plain = train(&experiment);
    for (kind, last) in [
        (Average::Tail { last: 100 }, 100),
        (Average::Ema { decay: 0.98 }, 300),
    ] {
        experiment.optimizer.average = Some(kind);
        let mut trainer = Trainer::new(&experiment).unwrap();
        let (mut sum, mut total) = (vec![0.0; 3], 0.0);
        for k in 1..=experiment.iterations {
            trainer.iterate().unwrap();
            let theta = trainer
                .policy()
                .expect("a policy network")
                .linear_weights()
                .unwrap();
            let weight = match kind {
                Average::Tail { .. } => f64::from(u8::from(k > experiment.iterations - last)),
                Average::Ema { decay } => decay.powi((experiment.iterations - k) as i32),
            };
            total += weight;
            sum.iter_mut()
                .zip(&theta)
                .for_each(|(s, t)| *s += weight * t);
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / total).collect();
        let average = trainer.averages().expect("an average is kept");
        assert_eq!(average.count as usize, last);
        assert_eq!(average.first, Some(experiment.iterations - last + 1));
        let averaged = average
            .networks
            .policy
            .as_ref()
            .unwrap()
            .linear_weights()
            .unwrap();
        for (a, m) in averaged.iter().zip(&mean) {
            assert!(
                (a - m).abs() < 1e-6,
                "{kind:?}: {averaged:?} against {mean:?}"
            );
        }
        assert_ne!(
            averaged,
            trainer
                .policy()
                .expect("a policy network")
                .linear_weights()
                .unwrap()
        );
        assert_eq!(
            trainer.policy().expect("a policy network").linear_weights(),
            plain.policy().expect("a policy network").linear_weights(),
            "averaging changed the trained iterate"
        );
    }
}
