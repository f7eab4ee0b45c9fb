//! Errors of the estimation crate.

use thiserror::Error;

/// What can go wrong computing precursors, building maps or identifying faults.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum EstimationError {
    /// The physics failed (bad parameters or a numerical blow-up).
    #[error(transparent)]
    Model(#[from] eha_model::ModelError),
    /// A precursor could not be computed.
    #[error("precursor `{precursor}`: {source}")]
    Dsp {
        /// Which precursor.
        precursor: &'static str,
        /// Why.
        source: eha_dsp::DspError,
    },
    /// The actual and expected records of a check do not match (different check, rate or length).
    #[error("check `{check}`: actual and monitor records differ ({reason})")]
    MismatchedRecords {
        /// Which check.
        check: String,
        /// How.
        reason: String,
    },
    /// A map, surrogate or estimator built for other settings than the ones in use.
    #[error("incompatible {what}: {reason}")]
    Incompatible {
        /// Which artefact.
        what: &'static str,
        /// Why.
        reason: String,
    },
    /// An argument out of range.
    #[error("`{field}` = {value} is out of range: {reason}")]
    OutOfRange {
        /// Argument name.
        field: String,
        /// Value.
        value: f64,
        /// Admissible range.
        reason: String,
    },
}
