//! Physics of a primary flight-control electrohydraulic actuator (EHA) for health monitoring and prognostics.
//!
//! Implements sections 3-7 of Dalla Vedova, Maggiore and Pace, "Proposal of prognostic parametric method applied
//! to an electrohydraulic servomechanism affected by multiple failures":
//! - [`DetailedModel`]: proportional position loop, two-stage flapper-nozzle servovalve, symmetric jack, Borello dry
//!   friction, hard stops, sensors with offset, noise and ADC, and six progressive [`Fault`]s;
//! - [`MonitorModel`]: the simplified nominal model the precursors compare against;
//! - [`TestSequence`] and [`Preflight`]: the preflight checks as data;
//! - [`Operating`]: a check's oil temperature and supply ([`Conditions`]) and what they do to the parameters;
//! - [`simulate`] and [`simulate_batch`]: run a sequence and record a [`Trace`].
//!
//! **Pure**: no I/O, no clock, no global state. Time is the step count times `dt`; randomness comes from seeds.
//! SI units everywhere; each public field says its unit.

pub mod conditions;
pub mod detailed;
pub mod error;
pub mod faults;
pub mod friction;
pub mod monitor;
pub mod params;
pub mod sequence;
mod sim;

pub use conditions::{Conditions, Envelope, Operating};
pub use detailed::DetailedModel;
pub use error::ModelError;
pub use faults::{Fault, FaultLevels};
pub use monitor::MonitorModel;
pub use params::{FaultMapping, Params, Tolerances};
pub use sequence::{Command, Dither, Excitation, Input, Preflight, TestSequence};
pub use sim::{simulate, simulate_batch, OutputGrid, RunSpec, Trace, Which};

#[cfg(test)]
mod tests;

/// A model the caller steps: one fixed integration step per call.
pub trait Actuator {
    /// Advances one step of [`Actuator::dt`] s with `input`. A numerical blow-up is an error, never data.
    fn step(&mut self, input: &Input) -> Result<(), ModelError>;
    /// The observable outputs after the last step.
    fn outputs(&self) -> Outputs;
    /// Integration step, s.
    fn dt(&self) -> f64;
    /// Whether the next [`Actuator::step`] reads its [`Input`]. A model that samples its inputs with zero-order
    /// hold (the servo-amplifier's sample rate) ignores them in between, so a driver may skip evaluating them.
    fn reads_input_next_step(&self) -> bool {
        true
    }
    /// Steps between two reads of the input (the cadence of [`Actuator::reads_input_next_step`]).
    fn input_period(&self) -> u64 {
        1
    }
    /// Checks the whole state for NaN or infinity.
    fn check_finite(&self) -> Result<(), ModelError>;
}

/// Observable outputs of a model at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Outputs {
    /// Time, s.
    pub t: f64,
    /// Command: jack position (closed loop) m, or current (open loop) A.
    pub com: f64,
    /// Servovalve current, A.
    pub cor: f64,
    /// Spool position as measured by the LVDT, m.
    pub xs: f64,
    /// Jack position as measured by its transducer, m.
    pub xj: f64,
    /// True spool position, m.
    pub xs_true: f64,
    /// True jack position, m.
    pub xj_true: f64,
    /// Flapper position, m.
    pub xf: f64,
    /// Differential pressure across the jack, Pa.
    pub p12: f64,
}
