//! What the estimator probes share: the estimator file, and one simulated unit's check against its own acceptance
//! baseline (the unit's build and noise from one seed, as `eha evaluate-rul`'s units are).

use eha_estimation::estimator::Surrogate;
use eha_estimation::preflight::{self, PreflightTraces};
use eha_estimation::{precursors, Precursors};
use eha_model::{FaultLevels, Params, Preflight, Tolerances};

/// Reads an estimator file (`.eha-cache/estimator-<key>.json`), panicking with its path when it does not parse.
pub fn surrogate(path: &str) -> Surrogate {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("estimator file {path}: {e}"));
    serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("estimator file {path}: {e}"))
}

/// The nominal actuator, the default preflight and the monitoring model's traces of it.
pub struct Bench {
    /// The nominal actuator's parameters.
    pub nominal: Params,
    /// The default preflight definition.
    pub pf: Preflight,
    /// The monitoring model's responses to it.
    pub expected: PreflightTraces,
}

impl Default for Bench {
    fn default() -> Self {
        Self::new()
    }
}

impl Bench {
    /// Runs the monitoring model on the default preflight.
    pub fn new() -> Self {
        let (nominal, pf) = (Params::nominal(), Preflight::default());
        let expected = preflight::run_monitor(&nominal, &pf).expect("monitoring-model preflight");
        Bench { nominal, pf, expected }
    }

    /// Unit `seed` (build and noise) at fault levels `truth`, severity: its check's precursors and its acceptance
    /// baseline's.
    pub fn check(&self, seed: u64, truth: [f64; 6]) -> (Precursors, Precursors) {
        let unit = self.nominal.with_variability(&Tolerances::default(), seed);
        let levels = FaultLevels::from_array(truth).expect("levels in [0, 1]");
        let tr = preflight::run_unit(&unit, &levels, seed, &self.pf).expect("preflight");
        let p = precursors::compute(&tr, &self.expected).expect("precursors");
        let base = eha_estimation::acceptance_precursors(&unit, seed, &self.pf, &self.expected).expect("baseline");
        (p, base)
    }
}
