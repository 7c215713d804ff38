//! The integration tests, one binary, in folders that mirror the library's
//! top-level modules (`problem/` tests `tpi::problem`, and so on; a test
//! through the binary sits with the module whose behaviour it checks), with
//! `common` shared and `layers` on the house itself. One binary links the
//! library once (fifteen took about two minutes of CI's build) and runs
//! every test on one pool of test threads.

mod common;
mod layers;

mod app;
mod approximator;
mod cli;
mod evaluation;
mod experiment;
mod io;
mod iteration;
mod problem;
mod trainer;
