//! Experiment files through the binary: bad ones refused in one line, naming
//! the file and the field.

mod refusals;
