//! The command line as a user types it: each command's outputs and `tpi
//! train`'s overrides.

mod commands;
mod train_options;
