//! The prior's settings as written (`[value.prior]`): its kind, form,
//! scale (a number or `"calibrated"`) and floor.

use serde::{Deserialize, Serialize};

use super::form::PriorForm;
use crate::approximator::Head;
use crate::foundation::validate::{Check, invalid, matrix};

/// A value network's prior: `V = q(x) g(s(x))` with
/// `q = (x - x_e)' P (x - x_e)` around the plant's operating point `x_e` and
/// `s` the network (docs/design.md, "The Riccati value prior").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum PriorConfig {
    /// `V = s(x)`, the paper's plain network.
    None,
    /// `P` from the game Riccati equation of the plant linearised at its
    /// operating point (the plain Riccati equation for DGPI), or given.
    Riccati {
        /// How the network scales `q`.
        #[serde(default)]
        form: PriorForm,
        /// `c`: a number, or `"calibrated"` (the default): the cost the
        /// linearisation's saturated controller pays from the initial states
        /// over `sum q` there.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        scale: Option<PriorScale>,
        /// The `unit` form's floor `f`, in `[0, c)`: `V = q (f + c
        /// softplus(z + shift))`, `V = c q` at the start and never below
        /// `f q` (default 0; 1 keeps the linearisation's `q` as the floor).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        floor: Option<f64>,
        /// `P` itself, n x n symmetric (default: solved from the linearisation).
        #[serde(rename = "P", default, skip_serializing_if = "Option::is_none")]
        p: Option<Vec<Vec<f64>>>,
    },
    /// `V = q exp(z(x) - z(x_e))`, with the game Riccati `P` of the
    /// linearisation (or given): the Hessian at `x_e` is `2 P` whatever the
    /// network's weights (docs/design.md, "The anchored value"). No scale.
    Anchored {
        /// `P` itself, n x n symmetric (default: solved from the linearisation).
        #[serde(rename = "P", default, skip_serializing_if = "Option::is_none")]
        p: Option<Vec<Vec<f64>>>,
    },
}

impl PriorConfig {
    /// Check the prior of a value network with `head` on a plant of `n`
    /// states.
    pub fn validate(&self, n: usize, head: Head) -> Check {
        let (p, form) = match self {
            PriorConfig::None => return Ok(()),
            PriorConfig::Riccati {
                p,
                form,
                scale,
                floor,
            } => {
                match floor {
                    Some(f) if !form.takes_floor() => {
                        let takes: Vec<String> = PriorForm::ALL
                            .into_iter()
                            .filter(|form| form.takes_floor())
                            .map(|form| format!("`form = \"{}\"`", form.name()))
                            .collect();
                        return invalid(
                            "value.prior.floor",
                            format!("a floor ({f}) belongs to {} only", takes.join(", ")),
                        );
                    }
                    Some(f) if !(f.is_finite() && *f >= 0.0) => {
                        return invalid(
                            "value.prior.floor",
                            format!("expected a floor >= 0 (below the scale), got {f}"),
                        );
                    }
                    _ => {}
                }
                validate_scale("value.prior.scale", scale.as_ref())?;
                if *form == PriorForm::Anchored {
                    return invalid(
                        "value.prior.form",
                        "expected \"one-plus\", \"unit\" or \"exp\" (the anchored value is `kind = \"anchored\"`)",
                    );
                }
                (p, *form)
            }
            PriorConfig::Anchored { p } => (p, PriorForm::Anchored),
        };
        if let Some(p) = p {
            matrix("value.prior.P", p, n, Some(n), "n x n")?;
        }
        if head != form.head() {
            let with = match self {
                PriorConfig::Anchored { .. } => "`value.prior.kind = \"anchored\"`".to_string(),
                _ => format!("`value.prior.form = \"{}\"`", form.name()),
            };
            return invalid(
                "value.head",
                format!("expected \"{}\" with {with}", form.head().name()),
            );
        }
        Ok(())
    }

    /// The prior as a run uses it, from the file's (`None`: absent, the
    /// default `riccati` prior); `None` for `kind = "none"`.
    pub fn settings(prior: Option<&PriorConfig>) -> Option<PriorSettings<'_>> {
        let (form, p, scale, floor) = match prior {
            Some(PriorConfig::None) => return None,
            Some(PriorConfig::Riccati {
                form,
                p,
                scale,
                floor,
            }) => (*form, p.as_ref(), scale.as_ref(), floor.unwrap_or(0.0)),
            Some(PriorConfig::Anchored { p }) => (PriorForm::Anchored, p.as_ref(), None, 0.0),
            None => (PriorForm::default(), None, None, 0.0),
        };
        Some(PriorSettings {
            form,
            p,
            scale: PriorScale::resolve(scale),
            floor,
        })
    }
}

/// The prior's scale `c` as written: a number or `"calibrated"`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum PriorScale {
    /// `c` itself.
    Given(f64),
    /// A word; `"calibrated"` is the only one (checked by validation).
    Named(String),
}

impl<'de> Deserialize<'de> for PriorScale {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = PriorScale;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "a positive number or \"{CALIBRATED}\"")
            }
            fn visit_f64<E>(self, v: f64) -> Result<PriorScale, E> {
                Ok(PriorScale::Given(v))
            }
            fn visit_i64<E>(self, v: i64) -> Result<PriorScale, E> {
                Ok(PriorScale::Given(v as f64))
            }
            fn visit_u64<E>(self, v: u64) -> Result<PriorScale, E> {
                Ok(PriorScale::Given(v as f64))
            }
            fn visit_str<E>(self, v: &str) -> Result<PriorScale, E> {
                Ok(PriorScale::Named(v.to_string()))
            }
        }
        deserializer.deserialize_any(Visitor)
    }
}

/// The word that asks for a calibrated scale.
pub const CALIBRATED: &str = "calibrated";

/// Check a scale as written at `field`: positive, or the word.
pub fn validate_scale(field: &str, scale: Option<&PriorScale>) -> Check {
    match scale {
        Some(PriorScale::Given(c)) if !(c.is_finite() && *c > 0.0) => invalid(
            field,
            format!("expected a positive number or \"{CALIBRATED}\", got {c}"),
        ),
        Some(PriorScale::Named(word)) if word != CALIBRATED => invalid(
            field,
            format!("expected a positive number or \"{CALIBRATED}\", got \"{word}\""),
        ),
        _ => Ok(()),
    }
}

/// `c` as a run resolves it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scale {
    /// Given.
    Given(f64),
    /// From a rollout of the linearisation's controller.
    Calibrated,
}

impl PriorScale {
    /// The scale a file asks for, `None` (absent) meaning the default.
    pub fn resolve(scale: Option<&PriorScale>) -> Scale {
        match scale {
            None => DEFAULT_SCALE,
            Some(PriorScale::Given(c)) => Scale::Given(*c),
            Some(PriorScale::Named(_)) => Scale::Calibrated,
        }
    }
}

/// The scale of a prior that leaves `scale` out: the cost the saturated
/// linearisation pays, which `P` alone can miss several times over
/// (docs/design.md, "The default value").
pub const DEFAULT_SCALE: Scale = Scale::Calibrated;

/// What a run's prior is made of: the form, `P` if given, the scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriorSettings<'a> {
    /// `h`.
    pub form: PriorForm,
    /// `P` as given.
    pub p: Option<&'a Vec<Vec<f64>>>,
    /// `c`.
    pub scale: Scale,
    /// The unit form's floor.
    pub floor: f64,
}
