//! The safety net (docs/design.md, "The safety net: rollback on a blow-up"): a
//! blow-up detector that rolls a run back to its last healthy checkpoint and
//! goes on with lower policy and disturbance rates.
//!
//! A blow-up is a non-finite loss or parameter, or a rise of `mean|H|`: its
//! mean over the last `window` iterations above `factor` times the lowest
//! such mean so far *and* above `relative` times `|mean l|` over the same
//! iterations. The second clause keeps a converged run, whose `mean|H|` is
//! a small noisy fraction of `l`, from being called blown up by a rise of
//! noise (the vehicle's crises reached `mean|H| / mean l` of 1, a converged
//! pendulum 0.17, the aircraft 0.006). A checkpoint is healthy when, as it
//! is written, the windowed `mean|H|` (over the iterations so far while the
//! window fills) is within `healthy` times its lowest.
//!
//! The rollback reads the checkpoint back exactly as a resume does, so it is
//! deterministic, and drops the checkpoints and metrics rows of the
//! abandoned stretch; the rate scale and the events travel in every later
//! checkpoint. A run killed after a rollback but before its next checkpoint
//! resumes from the healthy checkpoint, replays the blow-up and rolls back
//! the same way: the same result, bit for bit.
//!
//! The settings (`[rollback]`) sit beside the detector, below `experiment`,
//! which gathers them, and the trainer, which runs them.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::foundation::validate::{Check, invalid, positive};

/// `[rollback]`: the blow-up detector and what a rollback changes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RollbackConfig {
    /// Whether the run rolls back at all.
    pub enabled: bool,
    /// Iterations averaged by the detector.
    pub window: usize,
    /// A rise above this many times the lowest windowed `mean|H|` is a blow-up...
    pub factor: f64,
    /// ...when `mean|H|` is also above this share of mean `l`.
    pub relative: f64,
    /// A checkpoint is healthy within this many times the lowest.
    pub healthy: f64,
    /// The policy and disturbance rates are multiplied by this at each rollback.
    pub rate_factor: f64,
    /// Rollbacks at most; after them a rise goes on (the verdict sees it)
    /// and a non-finite loss ends the run.
    pub max: usize,
}

impl Default for RollbackConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            window: 100,
            factor: 4.0,
            relative: 0.5,
            healthy: 2.0,
            rate_factor: 0.5,
            max: 3,
        }
    }
}

impl RollbackConfig {
    /// Check the settings.
    pub fn validate(&self) -> Check {
        if self.window == 0 {
            return invalid("rollback.window", "expected at least 1 iteration");
        }
        positive("rollback.factor", self.factor)?;
        if !(self.relative.is_finite() && self.relative >= 0.0) {
            return invalid(
                "rollback.relative",
                format!("expected a number >= 0, got {}", self.relative),
            );
        }
        if !(self.healthy.is_finite() && self.healthy >= 1.0) {
            return invalid(
                "rollback.healthy",
                format!("expected a number >= 1, got {}", self.healthy),
            );
        }
        if !(self.rate_factor > 0.0 && self.rate_factor < 1.0) {
            return invalid(
                "rollback.rate_factor",
                format!("expected a number in (0, 1), got {}", self.rate_factor),
            );
        }
        Ok(())
    }
}

/// One rollback, as metrics' readers and `summary.json` see it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// The iteration the blow-up was seen at.
    pub detected: usize,
    /// The healthy checkpoint's iteration the run went back to.
    pub to: usize,
    /// What was seen: the windowed `mean|H|` over its lowest, or the
    /// divergence's message.
    pub reason: String,
    /// The policy and disturbance rates' scale from then on.
    pub rate_scale: f64,
}

impl std::fmt::Display for Event {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "rollback at iteration {} ({}): back to checkpoint {}, policy and disturbance rates x{}",
            self.detected, self.reason, self.to, self.rate_scale
        )
    }
}

/// The detector's state and the rollbacks so far; kept in checkpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RollbackState {
    /// `(mean|H|, mean l)` of the last `window` iterations.
    recent: VecDeque<(f64, f64)>,
    /// The lowest windowed `mean|H|` so far.
    lowest: Option<f64>,
    /// The newest healthy checkpoint's iteration.
    pub healthy_checkpoint: Option<usize>,
    /// The policy and disturbance rates' scale.
    pub rate_scale: f64,
    /// The rollbacks so far.
    pub events: Vec<Event>,
}

impl Default for RollbackState {
    fn default() -> Self {
        Self {
            recent: VecDeque::new(),
            lowest: None,
            healthy_checkpoint: None,
            rate_scale: 1.0,
            events: Vec::new(),
        }
    }
}

/// What the detector saw in an iteration.
#[derive(Debug, Clone, PartialEq)]
pub enum Alarm {
    /// Nothing.
    None,
    /// A rise: the windowed `mean|H|` over its lowest.
    Rise(f64),
}

impl RollbackState {
    /// Take an iteration's `mean|H|` and mean `l`; a rise, if one is seen
    /// (only once the window is full).
    pub fn observe(&mut self, config: &RollbackConfig, mean_abs_h: f64, mean_l: f64) -> Alarm {
        self.recent.push_back((mean_abs_h, mean_l));
        if self.recent.len() > config.window {
            self.recent.pop_front();
        }
        let (level, utility) = self.levels();
        let lowest = self.lowest.map_or(level, |low| low.min(level));
        self.lowest = Some(lowest);
        let ratio = level / lowest;
        let full = self.recent.len() == config.window;
        match full && ratio > config.factor && level > config.relative * utility.abs() {
            true => Alarm::Rise(ratio),
            false => Alarm::None,
        }
    }

    /// The means of `mean|H|` and of mean `l` over the window so far.
    fn levels(&self) -> (f64, f64) {
        let n = self.recent.len().max(1) as f64;
        let (h, l) = self
            .recent
            .iter()
            .fold((0.0, 0.0), |(h, l), &(a, b)| (h + a, l + b));
        (h / n, l / n)
    }

    /// Whether a checkpoint written now is healthy: the windowed `mean|H|`
    /// (over the iterations so far, while the window fills) finite and
    /// within `healthy` times its lowest.
    pub fn healthy(&self, config: &RollbackConfig) -> bool {
        let (level, _) = self.levels();
        self.lowest
            .is_some_and(|low| level.is_finite() && level <= config.healthy * low)
    }

    /// Where a rollback would go now: enabled, rollbacks left, and a
    /// healthy checkpoint's iteration.
    pub fn target(&self, config: &RollbackConfig) -> Option<usize> {
        (config.enabled && self.events.len() < config.max)
            .then_some(self.healthy_checkpoint)
            .flatten()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> RollbackConfig {
        RollbackConfig {
            window: 3,
            ..RollbackConfig::default()
        }
    }

    #[test]
    fn a_rise_above_factor_and_share_of_l_is_seen_once_the_window_is_full() {
        let c = config();
        let mut s = RollbackState::default();
        // A rise while the window fills is not an alarm.
        assert_eq!(s.observe(&c, 1.0, 1.0), Alarm::None);
        assert_eq!(s.observe(&c, 1.0, 1.0), Alarm::None);
        assert!(s.healthy(&c));
        assert_eq!(s.observe(&c, 1.0, 1.0), Alarm::None);
        // A rise of 5x the lowest, but below half of l: not a blow-up.
        for _ in 0..3 {
            assert_eq!(s.observe(&c, 5.0, 100.0), Alarm::None);
        }
        assert!(!s.healthy(&c));
        // Above half of l as well, once l's window has fallen.
        let alarms: Vec<Alarm> = (0..3).map(|_| s.observe(&c, 5.0, 1.0)).collect();
        assert_eq!(alarms, [Alarm::None, Alarm::None, Alarm::Rise(5.0)]);
    }

    #[test]
    fn the_target_needs_a_healthy_checkpoint_and_rollbacks_left() {
        let c = RollbackConfig { max: 1, ..config() };
        let mut s = RollbackState::default();
        assert_eq!(s.target(&c), None);
        s.healthy_checkpoint = Some(500);
        assert_eq!(s.target(&c), Some(500));
        s.events.push(Event {
            detected: 700,
            to: 500,
            reason: String::new(),
            rate_scale: 0.5,
        });
        assert_eq!(s.target(&c), None);
        let off = RollbackConfig {
            enabled: false,
            max: 3,
            ..c
        };
        assert_eq!(s.target(&off), None);
    }
}
