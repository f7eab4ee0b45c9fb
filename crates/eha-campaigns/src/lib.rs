//! The offline campaigns of the `eha` command, and its SVG figures:
//!
//! - [`identification`] (`eha evaluate`): the paper's map method and the six-fault estimator on the same simulated
//!   preflights of random fault pairs, six-fault combinations and healthy units: accuracy, interval coverage,
//!   alarms, speed;
//! - [`conditions`] (`eha evaluate --conditions`): the same across the operating envelope, scored per band of oil
//!   temperature and supply;
//! - [`rul`] (`eha evaluate-rul`): run-to-failure trajectories through the product's remaining-life chain
//!   (`eha_prognostics`), scored with the Saxena metrics, and the operational scenarios;
//! - [`maps_report`] (`eha maps`): the failure maps' usability as JSON or a table, every pair's figures, the
//!   sensitivity study's table;
//! - [`plot`]: the failure maps, the sensitivity study and a unit's history as SVG;
//! - [`trace_out`] (`eha sim`): one simulated trace as CSV or JSON.
//!
//! Not a pure core: the campaigns run on rayon's pool and time their identifications, the figures are written to
//! files. They print nothing: each returns its report (JSON for `--format json`) and writes its tables or its
//! per-case lines to the writer it is given; the command prints.

pub mod conditions;
pub mod identification;
pub mod maps_report;
pub mod one_check;
pub mod plot;
pub mod rul;
pub mod trace_out;

use std::path::PathBuf;
use thiserror::Error;

/// What can go wrong running a campaign or drawing a figure.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum CampaignError {
    /// An option out of its range, named as the `eha` command names it.
    #[error("{option} {reason}")]
    Option {
        /// The option (`--alpha`).
        option: &'static str,
        /// Why (`must be in (0, 1), got 1.5`).
        reason: String,
    },
    /// The trend settings the options make are not valid.
    #[error("{options}")]
    Settings {
        /// The options that make them.
        options: &'static str,
        /// Why.
        #[source]
        source: eha_rul::RulError,
    },
    /// A step of a campaign failed (the monitoring model's preflight).
    #[error("{step}")]
    Step {
        /// The step.
        step: &'static str,
        /// Why.
        #[source]
        source: eha_estimation::EstimationError,
    },
    /// The estimation chain failed on a simulated unit.
    #[error(transparent)]
    Estimation(#[from] eha_estimation::EstimationError),
    /// The physics failed on a simulated unit (or its fault levels are out of range).
    #[error(transparent)]
    Model(#[from] eha_model::ModelError),
    /// The remaining-life chain failed on a trajectory.
    #[error(transparent)]
    Rul(#[from] eha_rul::RulError),
    /// A figure could not be drawn.
    #[error("drawing {what} {}: {reason}", .path.display())]
    Draw {
        /// The figure (`the failure map`).
        what: &'static str,
        /// Its file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A file operation failed.
    #[error("{what} {}", .path.display())]
    Io {
        /// The operation (`creating the figure directory`).
        what: &'static str,
        /// Its file or folder.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// The `p`-quantile of `v` (sorted in place), by the nearest rank; NaN for no value.
fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * p).round() as usize]
}
