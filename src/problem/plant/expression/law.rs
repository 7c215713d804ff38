//! A state feedback written as formulas, `u = k(x)` (`tpi audit --controller
//! formula:"..."`): the same grammar, parser and tape as a formula plant's
//! dynamics, in the plant's state names and (for a formula plant) its
//! parameters, so a known control law (say the exact `u*` of
//! `nonlinear-exact`) can be audited beside the trained ones.

use std::collections::BTreeMap;

use burn::tensor::Tensor;

use super::parse::{Scope, parse};
use super::tape::{Batch, Tape};

/// `u = k(x)`, one formula per control, on one tape.
#[derive(Debug, Clone)]
pub struct FormulaLaw {
    tape: Tape,
    roots: Vec<usize>,
}

impl FormulaLaw {
    /// Parse `text`, the controls' formulas separated by `;`, in the names
    /// `states` and `parameters`; `controls` names what each formula gives.
    /// An error says which formula, where, and what is expected.
    pub fn compile(
        text: &str,
        states: &[String],
        parameters: &BTreeMap<String, f64>,
        controls: &[String],
    ) -> Result<Self, String> {
        let formulas: Vec<&str> = text.split(';').collect();
        if formulas.len() != controls.len() {
            return Err(format!(
                "expected {} formulas separated by `;`, one per control ({}), got {}",
                controls.len(),
                controls.join(", "),
                formulas.len()
            ));
        }
        let definitions = BTreeMap::new();
        let scope = Scope {
            states,
            controls: &[],
            disturbances: &[],
            parameters,
            definitions: &definitions,
            disturbances_allowed: false,
        };
        let mut tape = Tape::default();
        let roots = formulas
            .iter()
            .zip(controls)
            .map(|(f, name)| {
                let f = f.trim();
                parse(f, &scope)
                    .map(|e| tape.push(&e))
                    .map_err(|e| format!("the formula for `{name}`: {}", e.describe(f)))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { tape, roots })
    }

    /// The tape and its roots, one per control (for the ONNX export).
    pub fn tape(&self) -> (&Tape, &[usize]) {
        (&self.tape, &self.roots)
    }

    /// `u(x)` `[N, m]` for states `[N, n]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        // The scope holds no controls or disturbances, so the tape reads `x` only.
        let batch = Batch {
            u: x.clone(),
            w: x.clone(),
            x,
        };
        Tensor::cat(self.tape.evaluate(&self.roots, &batch), 1)
    }
}
