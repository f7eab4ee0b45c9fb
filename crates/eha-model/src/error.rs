//! Errors of the model crate. Every variant carries the data needed to act on it.

use thiserror::Error;

/// Everything that can go wrong while building or running a model.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ModelError {
    /// A parameter file could not be parsed as TOML.
    #[error("parameter file is not valid TOML: {message}")]
    Toml {
        /// The parser's message, with line and column.
        message: String,
    },
    /// A parameter the model needs is absent.
    #[error("missing parameter `{field}`")]
    MissingField {
        /// Dotted path, e.g. `jack.fdj`.
        field: String,
    },
    /// A key that the model does not know (likely a typo).
    #[error("unknown parameter `{field}`")]
    UnknownField {
        /// Dotted path of the unexpected key.
        field: String,
    },
    /// A parameter entry is not `{ value, unit, source }` or has the wrong type.
    #[error("parameter `{field}` is malformed: {reason}")]
    MalformedField {
        /// Dotted path.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A parameter was given in a unit other than the one the model expects.
    #[error("parameter `{field}` has unit `{found}`, expected `{expected}`")]
    WrongUnit {
        /// Dotted path.
        field: String,
        /// Unit string the model expects.
        expected: String,
        /// Unit string found in the file.
        found: String,
    },
    /// A parameter value is outside its physical range (e.g. a negative mass).
    #[error("parameter `{field}` = {value} is out of range: {reason}")]
    OutOfRange {
        /// Dotted path or argument name.
        field: String,
        /// The rejected value.
        value: f64,
        /// The admissible range, in words.
        reason: String,
    },
    /// A fault name that is not one of the six public names.
    #[error("unknown fault `{name}` (expected one of: spool_friction, jack_friction, radial_clearance, corner_radius, torque_motor, filter_clogging)")]
    UnknownFault {
        /// The rejected name.
        name: String,
    },
    /// A fault level outside [0, 1] or not finite.
    #[error("fault `{name}` level {level} is outside [0, 1]")]
    FaultLevelOutOfRange {
        /// Public fault name.
        name: String,
        /// The rejected level.
        level: f64,
    },
    /// The integration produced a non-finite state: a numerical blow-up, never returned as data.
    #[error("numerical blow-up at t = {time_s} s: state `{state}` = {value} (time step {dt_s} s too large?)")]
    NonFinite {
        /// Simulated time of the first non-finite state, s.
        time_s: f64,
        /// Name of the offending state variable.
        state: &'static str,
        /// Its value (NaN or infinite).
        value: f64,
        /// Integration step in use, s.
        dt_s: f64,
    },
}
