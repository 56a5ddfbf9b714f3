//! The library's one error type. Every fallible call returns `Result<T>`; the
//! message names the thing that was wrong and what was expected.

use std::path::PathBuf;

pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What makes a forward overflow, for the error a non-finite Δq raises.
pub const NON_FINITE_HINT: &str = "the forward overflowed: the weights may hold values too large for f32 arithmetic (a diverged training run: see its log.csv) or the observation may lie far outside what the model was trained on";

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// No adapter matched the requested choice.
    #[error(
        "no {wanted} adapter found (looked for {looked_for}; adapters present: {present}). {hint}"
    )]
    NoAdapter {
        wanted: String,
        looked_for: String,
        present: String,
        hint: String,
    },

    /// `--adapter` / `AVOID_ADAPTER` held something we do not understand.
    #[error("unknown adapter choice {0:?}: expected one of auto, gpu, software, cpu")]
    BadAdapterChoice(String),

    #[error("could not open a device on adapter {adapter:?}: {message}")]
    RequestDevice { adapter: String, message: String },

    /// A wgpu validation error caught by an error scope (never a panic).
    #[error("GPU validation error in {context}: {message}")]
    Validation { context: String, message: String },

    #[error("GPU out of memory in {context}")]
    OutOfMemory { context: String },

    /// A GPU error reported outside any error scope (device lost, internal error).
    #[error("GPU error: {0}")]
    Device(String),

    /// A tensor or argument with the wrong shape.
    #[error("shape mismatch for {what}: expected {expected}, got {got}")]
    Shape {
        what: String,
        expected: String,
        got: String,
    },

    /// An argument outside what an operation supports.
    #[error("invalid argument {what}: {why}")]
    InvalidArgument { what: String, why: String },

    /// The adapter lacks a feature the operation needs.
    #[error("the adapter does not support {feature}: {why}")]
    Unsupported { feature: String, why: String },

    #[error("reading back {what} from the GPU failed: {message}")]
    Readback { what: String, message: String },

    /// The OS error is in the message, not also the `source()`: a report
    /// (anyhow's "Caused by") would print it twice.
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },

    #[error("{what}: {message}")]
    Format { what: String, message: String },

    /// A result held NaN or infinity; it is never handed on as an answer.
    #[error("{what} is not finite at {at}; {hint}")]
    NonFinite {
        what: String,
        at: String,
        hint: String,
    },
}

impl Error {
    pub fn shape(what: impl Into<String>, expected: impl ToString, got: impl ToString) -> Self {
        Error::Shape {
            what: what.into(),
            expected: expected.to_string(),
            got: got.to_string(),
        }
    }

    pub fn invalid(what: impl Into<String>, why: impl Into<String>) -> Self {
        Error::InvalidArgument {
            what: what.into(),
            why: why.into(),
        }
    }

    /// The first non-finite element of `values` (rows of `width`), if any.
    pub fn check_finite(what: &str, values: &[f32], width: usize, hint: &str) -> Result<(), Self> {
        match values.iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(i) => Err(Error::NonFinite {
                what: what.into(),
                at: format!("row {}, element {} ({})", i / width, i % width, values[i]),
                hint: hint.into(),
            }),
        }
    }

    pub fn io(path: impl Into<PathBuf>, error: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            error,
        }
    }
}
