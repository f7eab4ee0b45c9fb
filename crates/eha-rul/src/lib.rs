//! Remaining useful life of an actuator from its health history: pure code, no I/O, no clock.
//!
//! - [`trend`]: one fault's degradation trend over flight cycles, a Bayesian mixture of a stationary, a linear, an
//!   exponential and a change-of-rate model weighted by evidence, and its sampled cycles-to-limit;
//! - [`breaks`]: changes of level in a fault's estimates (a jump is not wear: the trend restarts at it);
//! - [`unit`]: a unit's remaining life, the earliest (draw by draw) over its resolvable faults, with the fault that
//!   drives it, or why there is none yet;
//! - [`metrics`]: the Saxena et al. (2010) offline prognostic metrics (α-λ accuracy, prognostic horizon, relative
//!   accuracy, convergence) over a run-to-failure prediction profile;
//! - [`peers`]: the predictors a practitioner tries first (least-squares lines, MATLAB's exponential degradation
//!   model), scored beside the chain.

pub mod breaks;
pub mod metrics;
pub mod peers;
#[cfg(test)]
mod tests;
pub mod trend;
pub mod unit;

pub use breaks::{BreakConfig, LevelBreak};
pub use trend::{ComponentSummary, FaultLife, ModelKind, Observation, Trend, TrendConfig};
pub use unit::{CrossTalk, FaultSeries, UnitConfig, UnitLife};

use thiserror::Error;

/// What can go wrong fitting a trend or predicting a remaining life.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum RulError {
    /// A setting out of its range.
    #[error("invalid RUL setting `{field}`: {reason}")]
    Config {
        /// The setting.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// An observation that is not a valid estimate.
    #[error("observation {index}: {reason}")]
    Observation {
        /// Its index in the input.
        index: usize,
        /// Why.
        reason: String,
    },
    /// Too little history.
    #[error("{have} {what}, at least {need} needed")]
    NotEnough {
        /// What there is.
        have: usize,
        /// What is needed.
        need: usize,
        /// Of what.
        what: &'static str,
    },
    /// A fit that failed numerically.
    #[error("numerical failure: {0}")]
    Numerical(String),
}
