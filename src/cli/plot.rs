//! `tpi plot`: a run's learning curves as PNG. For linear policies each gain
//! against the iteration with the exact `theta*` dashed (paper Fig. 2); for
//! networks `mean|H|` and `mean H` (paper Fig. 3). Training draws it too.

use std::path::PathBuf;

use clap::Args;

use crate::foundation::error::Result;
use crate::io::learning_curves;

/// Arguments of `tpi plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// A run folder (with metrics.csv and experiment.toml).
    run: PathBuf,
}

/// Draw and say where.
pub fn run(args: PlotArgs) -> Result<()> {
    let path = learning_curves(&args.run)?;
    println!("wrote {}", path.display());
    Ok(())
}
