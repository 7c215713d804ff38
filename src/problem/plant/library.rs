//! A plant implemented in Rust outside this crate (the library route,
//! `examples/pendulum.rs`): the configuration carries the code that builds
//! the plant, so everything that takes an experiment (the trainer, the
//! value prior, the mirror check) takes it too. A file can only name one
//! (`kind = "library"`, as a run folder's `experiment.toml` records it): the
//! code is attached in Rust, and `tpi` says so instead of guessing.

use std::fmt;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::{Dims, Plant};
use crate::foundation::compute::Compute;
use crate::foundation::validate::{Check, invalid};

/// Builds the plant on a compute (the run's, and f64 for the linearisation).
pub type BuildPlant = dyn Fn(&Compute) -> Box<dyn Plant> + Send + Sync;

/// A Rust plant: its signals' names (from its labels) and its constructor.
#[derive(Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LibraryPlantConfig {
    /// State names, in order.
    pub states: Vec<String>,
    /// Control names.
    pub controls: Vec<String>,
    /// Disturbance names.
    pub disturbances: Vec<String>,
    #[serde(skip)]
    build: Option<Arc<BuildPlant>>,
}

impl LibraryPlantConfig {
    /// The plant `build` makes; its names are read from one it builds.
    pub fn new(build: impl Fn(&Compute) -> Box<dyn Plant> + Send + Sync + 'static) -> Self {
        let plant = build(&Compute::exact());
        let labels = plant.labels();
        let names = |v: Vec<(String, String)>| v.into_iter().map(|(n, _)| n).collect();
        Self {
            states: names(labels.states.clone()),
            controls: names(labels.controls.clone()),
            disturbances: names(labels.disturbances(plant.dims().q)),
            build: Some(Arc::new(build)),
        }
    }

    /// The plant's dimensions from its names.
    pub fn dims(&self) -> Dims {
        Dims {
            n: self.states.len(),
            m: self.controls.len(),
            q: self.disturbances.len(),
        }
    }

    /// Build it (the configuration is validated: it has its constructor).
    pub(super) fn build(&self, compute: &Compute) -> Box<dyn Plant> {
        let build = self.build.as_ref().expect("a validated library plant");
        build(compute)
    }
}

pub(crate) fn validate(p: &LibraryPlantConfig) -> Check<Dims> {
    let Some(build) = &p.build else {
        return invalid(
            "plant.kind",
            "a `library` plant is Rust code attached with `PlantConfig::Library(LibraryPlantConfig::new(...))` (examples/pendulum.rs); tpi cannot build it from a file",
        );
    };
    let dims = build(&Compute::exact()).dims();
    if dims != p.dims() {
        return invalid(
            "plant",
            format!(
                "the plant has {} states, {} controls and {} disturbances, its names {}, {} and {}",
                dims.n,
                dims.m,
                dims.q,
                p.states.len(),
                p.controls.len(),
                p.disturbances.len()
            ),
        );
    }
    Ok(dims)
}

impl PartialEq for LibraryPlantConfig {
    /// The same names and the same constructor.
    fn eq(&self, other: &Self) -> bool {
        let same_code = match (&self.build, &other.build) {
            (Some(a), Some(b)) => Arc::ptr_eq(a, b),
            (None, None) => true,
            _ => false,
        };
        same_code
            && (&self.states, &self.controls, &self.disturbances)
                == (&other.states, &other.controls, &other.disturbances)
    }
}

impl fmt::Debug for LibraryPlantConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LibraryPlantConfig")
            .field("states", &self.states)
            .field("controls", &self.controls)
            .field("disturbances", &self.disturbances)
            .field("attached", &self.build.is_some())
            .finish()
    }
}
