//! The three approximators of a run side by side, and their burn records
//! (`value.bpk`, `policy.bpk`, `disturbance.bpk`; the iterate average's with
//! `.average` before the extension).

use std::path::Path;

use burn::module::Module;

use super::{Policy, Value};
use crate::foundation::error::{Error, Result};

/// Value, control policy and disturbance policy (`None` for DGPI).
#[derive(Debug, Clone)]
pub struct Networks {
    /// `V(x; omega)`.
    pub value: Value,
    /// `u(x; theta)`; `None` where the control is the greedy law of the
    /// value (`policy.kind = "greedy"`).
    pub policy: Option<Policy>,
    /// `w(x; eta)`, TPI's.
    pub disturbance: Option<Policy>,
}

impl Networks {
    /// Write the records into `folder`, each named `<role><suffix>.bpk`.
    pub fn save(&self, folder: &Path, suffix: &str) -> Result<()> {
        save_record(&self.value, &folder.join(format!("value{suffix}.bpk")))?;
        if let Some(p) = &self.policy {
            save_record(p, &folder.join(format!("policy{suffix}.bpk")))?;
        }
        if let Some(d) = &self.disturbance {
            save_record(d, &folder.join(format!("disturbance{suffix}.bpk")))?;
        }
        Ok(())
    }

    /// These networks with the weights of the records written by
    /// [`save`](Self::save); an error naming the file if one is missing or
    /// does not fit.
    pub fn load(self, folder: &Path, suffix: &str) -> Result<Self> {
        let path = |role: &str| folder.join(format!("{role}{suffix}.bpk"));
        Ok(Self {
            value: load_record(self.value, &path("value"), "value")?,
            policy: match self.policy {
                Some(p) => Some(load_record(p, &path("policy"), "policy")?),
                None => None,
            },
            disturbance: match self.disturbance {
                Some(d) => Some(load_record(d, &path("disturbance"), "disturbance")?),
                None => None,
            },
        })
    }
}

/// Write a module's burn record to `path`.
fn save_record<M: Module>(module: &M, path: &Path) -> Result<()> {
    module
        .clone()
        .save_file(path)
        .map_err(|e| Error::io(path, e))
}

fn load_record<M: Module>(module: M, path: &Path, role: &str) -> Result<M> {
    if !path.is_file() {
        return Err(Error::input(format!(
            "{}: missing from the checkpoint",
            path.display()
        )));
    }
    module.try_load_file(path).map_err(|e| {
        Error::input(format!(
            "{}: cannot be loaded into the experiment's {role} network (corrupt, or another architecture): {e}",
            path.display()
        ))
    })
}
