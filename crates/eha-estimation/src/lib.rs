//! Fault identification for the EHA from its preflight checks (paper sections 8-9, and beyond).
//!
//! - [`preflight`]: run a preflight sequence on a unit (detailed model) and on the monitoring model;
//! - [`precursors`]: the failure precursors of one preflight (FFT features, C, E(tau), and a few more);
//! - [`sensitivity`]: how each precursor responds to each fault against healthy scatter;
//! - [`maps`]: failure maps of the 15 fault pairs, their usability, and the paper's map-intersection method;
//! - [`estimator`]: the six-fault Bayesian estimator on a polynomial surrogate;
//! - [`alerts`]: alert levels from estimates and their intervals;
//!
//! Pure: no I/O, no clock. Parallel work uses rayon's pool.

pub mod alerts;
pub mod error;
pub mod estimator;
pub mod maps;
pub mod precursors;
pub mod preflight;
pub mod sensitivity;

pub use error::EstimationError;
pub use precursors::Precursors;
