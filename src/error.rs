//! The crate-wide error: every message says which file, line, node or element is at fault and,
//! where it can, what to do about it.

use std::path::PathBuf;

/// Errors of every stage. Stage-specific errors convert into it with `?`.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A text file has a bad line.
    #[error("{file}:{line}: {message}")]
    Parse {
        file: String,
        line: usize,
        message: String,
    },
    /// Input that is well formed but cannot be used (says what and how to fix it).
    #[error("{0}")]
    Invalid(String),
    /// A patient fit ran to the end but its checks say the face is not on the patient (the
    /// reasons); its outputs are written for inspection. `facetwin` exits with
    /// [`Error::FIT_FAILED_EXIT_CODE`].
    #[error("the fit failed its checks: {0}")]
    FitFailed(String),
    /// The finite element solver failed.
    #[cfg(not(target_arch = "wasm32"))]
    #[error(transparent)]
    Solve(#[from] crate::fem::SolveError),
    /// A ROM file could not be decoded or evaluated.
    #[error(transparent)]
    Rom(#[from] crate::rom::RomError),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error that names the file.
    /// The exit code of `facetwin model fit` when the fit's status is `failed`.
    pub const FIT_FAILED_EXIT_CODE: i32 = 3;

    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// A parse error at a 1-based line of a file.
    pub fn parse(file: impl Into<String>, line: usize, message: impl Into<String>) -> Self {
        Error::Parse {
            file: file.into(),
            line,
            message: message.into(),
        }
    }
}
