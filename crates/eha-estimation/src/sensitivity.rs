//! Sensitivity study: for each fault alone, how each precursor moves over severity 0..1, whether monotonically,
//! and how far compared with its scatter over healthy units (variability and sensor noise).

use crate::error::EstimationError;
use crate::maps;
use crate::precursors;
use crate::preflight;
use eha_model::{Fault, FaultLevels, Params, Preflight, Tolerances};
use rayon::prelude::*;
use serde::Serialize;

/// The study's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Sensitivity {
    /// Precursor names.
    pub precursors: Vec<String>,
    /// Severity levels swept.
    pub levels: Vec<f64>,
    /// Healthy-unit mean per precursor.
    pub healthy_mean: Vec<f64>,
    /// Healthy-unit standard deviation per precursor.
    pub healthy_sd: Vec<f64>,
    /// One entry per fault, in canonical order.
    pub faults: Vec<FaultSensitivity>,
}

/// How the precursors respond to one fault.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultSensitivity {
    /// Public fault name.
    pub fault: String,
    /// Precursor values, `[level index][precursor index]` (nominal unit, noise-free sensors).
    pub values: Vec<Vec<f64>>,
    /// Whether each precursor is monotonic over the sweep (within half a healthy sigma).
    pub monotonic: Vec<bool>,
    /// Shift from level 0 to level 1 in healthy standard deviations, signed.
    pub shift_sigma: Vec<f64>,
}

/// Runs the study: `levels` severities for each fault alone, `healthy_units` healthy units for the scatter.
pub fn study(
    nominal: &Params,
    tol: &Tolerances,
    preflight: &Preflight,
    levels: &[f64],
    healthy_units: usize,
) -> Result<Sensitivity, EstimationError> {
    let expected = preflight::run_monitor(nominal, preflight)?;
    let (names, healthy_mean, healthy_sd) =
        maps::healthy_scatter(nominal, tol, preflight, &expected, healthy_units, 9_000)?;
    let unit = maps::map_unit(nominal);
    let faults = Fault::ALL
        .par_iter()
        .map(|&f| {
            let values: Vec<Vec<f64>> = levels
                .iter()
                .map(|&l| {
                    let tr = preflight::run_unit(&unit, &FaultLevels::NONE.with(f, l)?, 1, preflight)?;
                    Ok(precursors::compute(&tr, &expected)?.values)
                })
                .collect::<Result<_, EstimationError>>()?;
            let k = names.len();
            let monotonic = (0..k)
                .map(|j| {
                    let tol = 0.5 * healthy_sd[j];
                    let up = values.windows(2).all(|w| w[1][j] >= w[0][j] - tol);
                    let down = values.windows(2).all(|w| w[1][j] <= w[0][j] + tol);
                    up || down
                })
                .collect();
            let shift_sigma = (0..k).map(|j| (values[values.len() - 1][j] - values[0][j]) / healthy_sd[j]).collect();
            Ok(FaultSensitivity { fault: f.as_str().into(), values, monotonic, shift_sigma })
        })
        .collect::<Result<_, EstimationError>>()?;
    Ok(Sensitivity { precursors: names, levels: levels.to_vec(), healthy_mean, healthy_sd, faults })
}
