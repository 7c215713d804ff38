//! One error type for the whole crate, so the binary can map every failure to a
//! one-line message and an exit code (2 for bad input, 130 for Ctrl-C, 1 otherwise).

use std::fmt;

/// What went wrong, sorted by who can fix it.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// The user's input (experiment file, flag, checkpoint) is wrong: exit code 2.
    Input(String),
    /// Training produced a non-finite loss or parameter.
    Diverged(String),
    /// Reading or writing a file failed.
    Io(String),
    /// The user pressed Ctrl-C; the message says what was saved.
    Interrupted(String),
}

impl Error {
    /// Exit code for the binary: 2 for bad input (as clap uses), 130 after
    /// Ctrl-C (the shell's convention), 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Input(_) => 2,
            Error::Interrupted(_) => 130,
            Error::Diverged(_) | Error::Io(_) => 1,
        }
    }

    /// Shorthand for an input error.
    pub fn input(message: impl Into<String>) -> Self {
        Error::Input(message.into())
    }

    /// The same error, an input error's message prefixed with where the
    /// input came from (`source: ...`).
    pub fn from_source(self, source: &str) -> Self {
        match self {
            Error::Input(m) => Error::Input(format!("{source}: {m}")),
            other => other,
        }
    }

    /// An I/O error that names the path it happened on.
    pub fn io(path: &std::path::Path, err: impl fmt::Display) -> Self {
        Error::Io(format!("{}: {err}", path.display()))
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Input(m) | Error::Io(m) | Error::Interrupted(m) => f.write_str(m),
            Error::Diverged(m) => write!(f, "training diverged: {m}"),
        }
    }
}

impl std::error::Error for Error {}

/// Result with the crate's error.
pub type Result<T> = std::result::Result<T, Error>;
