//! The plant's settings as written in `[plant]`: names, formulas, the cost,
//! the operating point and a known answer. Checking them is `check.rs`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// The plant's formulas and names, as written in `[plant]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpressionPlantConfig {
    /// State names, in order (the formulas' names for `x`).
    pub states: Vec<String>,
    /// State units, for outputs (default unknown).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub state_units: Vec<String>,
    /// Control names, in order.
    pub controls: Vec<String>,
    /// Control units.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub control_units: Vec<String>,
    /// Disturbance names, in order.
    pub disturbances: Vec<String>,
    /// Disturbance units.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub disturbance_units: Vec<String>,
    /// `xdot`, one formula per state, in the states' order.
    pub dynamics: Vec<String>,
    /// The cost `l(x, u)` as a formula; or give `Q` and `R`. The game's
    /// `- gamma^2 |w|^2` is added by tpi.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cost: Option<String>,
    /// State weight, n x n: the cost `e'Qe + v'Rv`, `e = x - x_e`, `v = u - u_e`.
    #[serde(rename = "Q", default, skip_serializing_if = "Option::is_none")]
    pub q: Option<Vec<Vec<f64>>>,
    /// Control weight, m x m.
    #[serde(rename = "R", default, skip_serializing_if = "Option::is_none")]
    pub r: Option<Vec<Vec<f64>>>,
    /// Disturbance attenuation level: the utility charges `gamma^2 |w|^2`.
    pub gamma: f64,
    /// Named constants, usable in every formula.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub parameters: BTreeMap<String, f64>,
    /// Named formulas, usable in the dynamics, the cost and each other (in
    /// any order, without cycles); each is computed once per call.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub definitions: BTreeMap<String, String>,
    /// Where `tpi gare` and the value prior linearise (default the origin):
    /// an equilibrium at which the cost is zero and smallest.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub operating_point: Option<OperatingPointConfig>,
    /// A known answer of the game, if there is one: training ends by holding
    /// the networks against it (summary.json, `exact`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solution: Option<SolutionConfig>,
}

/// `V*`, `u*` and `w*` as formulas in the states and the parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolutionConfig {
    /// `V*`.
    pub value: String,
    /// `u*`, one formula per control.
    pub control: Vec<String>,
    /// `w*`, one formula per disturbance.
    pub disturbance: Vec<String>,
}

/// `x_e` and `u_e`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatingPointConfig {
    /// `x_e`, one value per state.
    pub state: Vec<f64>,
    /// `u_e`, one value per control (default zeros).
    #[serde(default)]
    pub control: Vec<f64>,
}
