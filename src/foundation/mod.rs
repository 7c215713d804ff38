//! Foundations under everything else: errors and their exit codes, the
//! checks a setting passes, the backend and its tensors, the host's cores
//! and memory, the run's thread pool, the allocator.

pub mod allocator;
pub mod compute;
pub mod error;
pub mod host;
pub mod json;
pub mod parallel;
pub mod validate;
