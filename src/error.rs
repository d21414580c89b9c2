//! The library's one error type.
//!
//! Every variant that a user can cause names the offending value and what is allowed, in one
//! sentence, so that `main` can print it as it is. [`Error::is_invalid_input`] tells `main` which
//! exit status to use (2 for bad input, 1 for everything else).

use std::path::PathBuf;

/// Errors of `phasedp`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A scenario key was given a value outside its allowed range or of the wrong type.
    #[error("scenario key `{key}` = {} is not allowed: {allowed}", quote(.value))]
    InvalidValue {
        /// Dotted key, e.g. `contact.friction`.
        key: String,
        /// The value as the user wrote it.
        value: String,
        /// What is allowed, e.g. "must be positive and finite".
        allowed: String,
    },
    /// A scenario key that does not exist (a typo must not fall back to a default).
    #[error("unknown scenario key `{}`; known keys are {known}", quote(.key))]
    UnknownKey {
        /// The key as written.
        key: String,
        /// The list of known keys.
        known: String,
    },
    /// A scenario file or `--set` override that is not valid TOML.
    #[error("{source_name} is not valid TOML: {message}")]
    Toml {
        /// The file name or the `--set` text.
        source_name: String,
        /// The parser's message, on one line.
        message: String,
    },
    /// The scenario file given with `--config` cannot be read.
    #[error("cannot read scenario file {path}: {source}")]
    ScenarioFile {
        /// The path as given.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A command-line option with a malformed or out-of-range value.
    #[error("option `{option}` = {} is not allowed: {allowed}", quote(.value))]
    InvalidOption {
        /// The option, e.g. `--grid`.
        option: String,
        /// The value as the user wrote it.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// A grid too large for host memory or for the GPU's limits.
    #[error("grid {nt}x{nd} is too large: {reason}")]
    GridTooLarge {
        /// Nodes along θ.
        nt: usize,
        /// Nodes along θ̇.
        nd: usize,
        /// Why, with the numbers.
        reason: String,
    },
    /// `--backend gpu` was asked for but no wgpu adapter was found.
    #[error("no GPU adapter found (asked for with --backend gpu); install a Vulkan driver (for a software one: apt-get install mesa-vulkan-drivers) or use --backend cpu")]
    NoAdapter,
    /// A phase-plane problem (`--problem FILE.npz`, `phasedp.Problem`) that cannot be solved as
    /// given, in one sentence naming the array or value and what is allowed.
    #[error("problem {source_name}: {message}")]
    Problem {
        /// The file name, or `arrays` for a problem given in memory.
        source_name: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// The GPU device failed (request, validation, mapping).
    #[error("GPU error: {0}")]
    Gpu(String),
    /// Reading or writing a file failed.
    #[error("cannot {action} {path}: {source}")]
    Io {
        /// "write", "read", "create directory", ...
        action: &'static str,
        /// The file concerned.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Rendering a plot failed.
    #[error("cannot render {what}: {message}")]
    Plot {
        /// The figure.
        what: String,
        /// The drawing backend's message.
        message: String,
    },
    /// No plan exists for the scenario (neither the curves nor the DP reach the goal).
    #[error("no plan: {0}")]
    Unreachable(String),
    /// A plan was made but a palm motion failed the physics check (the files are written).
    #[error("{0}")]
    PhysicsCheck(String),
    /// The caller cancelled the run (Ctrl-C, or a front end's cancellation flag).
    #[error("cancelled before the run was complete; earlier outputs are as they were")]
    Cancelled,
    /// A request to `phasedp serve` that cannot be taken, in one sentence.
    #[error("{0}")]
    Request(String),
    /// The program's own failure, not the input's (a worker thread that panicked or was lost).
    #[error("{0}")]
    Internal(String),
}

/// The most characters of a user's value that an error message repeats.
pub const QUOTE_CHARS: usize = 48;

/// `value`, cut to [`QUOTE_CHARS`] characters (with the total length named) so that a
/// megabyte-long value is not echoed whole.
pub fn quote(value: &str) -> String {
    let n = value.chars().count();
    if n <= QUOTE_CHARS {
        value.to_string()
    } else {
        let head: String = value.chars().take(QUOTE_CHARS).collect();
        format!("{head}… ({n} characters)")
    }
}

impl Error {
    /// Whether the error is the user's input (exit status 2) rather than a failure (exit status 1).
    pub fn is_invalid_input(&self) -> bool {
        matches!(
            self,
            Error::InvalidValue { .. }
                | Error::UnknownKey { .. }
                | Error::Toml { .. }
                | Error::InvalidOption { .. }
                | Error::ScenarioFile { .. }
                | Error::GridTooLarge { .. }
                | Error::Problem { .. }
                | Error::Request(_)
        )
    }

    /// Shorthand for [`Error::InvalidValue`].
    pub fn invalid(key: &str, value: impl std::fmt::Display, allowed: impl Into<String>) -> Self {
        Error::InvalidValue {
            key: key.to_string(),
            value: crate::text::tidy_value(&value.to_string()),
            allowed: allowed.into(),
        }
    }

    /// Shorthand for [`Error::InvalidOption`].
    pub fn option(option: &str, value: impl std::fmt::Display, allowed: impl Into<String>) -> Self {
        Error::InvalidOption {
            option: option.to_string(),
            value: crate::text::tidy_value(&value.to_string()),
            allowed: allowed.into(),
        }
    }

    /// The same error with an option's library name (`model_error`) spelt as `spell` writes it
    /// (`--model-error` on the command line, `model_error=` in Python): each front end adds its
    /// spelling to the library's sentence.
    pub fn spelt(self, spell: impl Fn(&str) -> String) -> Self {
        match self {
            Error::InvalidOption {
                option,
                value,
                allowed,
            } if !option.starts_with('-') => Error::InvalidOption {
                option: spell(&option),
                value,
                allowed,
            },
            other => other,
        }
    }

    /// Shorthand for [`Error::Io`].
    pub fn io(action: &'static str, path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            action,
            path: path.into(),
            source,
        }
    }
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
