//! The one error type of the library: every failure names the file (or option) and the place,
//! so the CLI can print a single line and exit with code 2.
use std::path::{Path, PathBuf};

/// Library result alias.
pub type Result<T, E = Error> = std::result::Result<T, E>;

#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A malformed or unusable input file: `path`, and where in it (`place`: a line, a field, a record).
    #[error("{}: {place}: {message}", path.display())]
    Input { path: PathBuf, place: String, message: String },
    /// An operating-system error while reading or writing `path`.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A bad option: `context` names the profile/stage/flag, `key` the option.
    #[error("{context}: option `{key}`: {message}")]
    Option { context: String, key: String, message: String },
    /// A rule file that does not compile; `rendered` holds the full diagnostics.
    #[error("{summary}")]
    Rules { summary: String, rendered: String },
    /// Anything else that the user can act on.
    #[error("{0}")]
    Usage(String),
}

impl Error {
    pub fn input(path: impl AsRef<Path>, place: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Input { path: path.as_ref().to_path_buf(), place: place.into(), message: message.into() }
    }
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io { path: path.as_ref().to_path_buf(), source }
    }
    pub fn option(context: impl Into<String>, key: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Option { context: context.into(), key: key.into(), message: message.into() }
    }
    pub fn usage(message: impl Into<String>) -> Self {
        Error::Usage(message.into())
    }
    /// Process exit code for this error (the CLI contract: 2 = error).
    pub fn exit_code(&self) -> i32 {
        2
    }
}
