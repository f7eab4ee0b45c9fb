//! The training plan of an estimator: the sizes of its simulated sets, their seeds, and the training itself.
//!
//! A plan, with the inputs (parameter files, preflight, format versions), determines the estimator bit for bit.
//! The shipped estimator is [`TrainingPlan::shipped`]'s; each set has its own seed ([`SEEDS`]), apart from one
//! another and from the generators of `eha evaluate` and `eha evaluate-rul`, so the estimator never sees a unit it
//! is evaluated on.

use super::SURROGATE_FORMAT;
use super::{
    simulate_cases, simulate_condition_cases, simulate_monitored_cases, simulate_plane_cases, Estimator, Surrogate,
    TrainingSet,
};
use crate::error::EstimationError;
use crate::preflight::PreflightTraces;
use eha_model::{Params, Preflight, Tolerances};
use serde::{Deserialize, Serialize};

/// Default training units of the estimator's surrogate.
pub const DEFAULT_TRAINING: usize = 6000;
/// Default held-out calibration preflights.
pub const DEFAULT_CALIBRATION: usize = 400;
/// Default simulated monitored units of the mean-error table.
pub const DEFAULT_BIAS_CASES: u64 = 2000;
/// Default units per node of the plane correction (none).
pub const DEFAULT_PLANE_UNITS: usize = 0;
/// Default units of the cross-talk measurement.
pub const DEFAULT_CROSS_TALK_CASES: usize = 600;
/// Default polynomial degree of the surrogate.
pub const DEFAULT_DEGREE: u32 = 4;
/// Probability that a fault is absent from a training or calibration unit (each fault drawn independently; the
/// healthy calibration units have none).
pub const ABSENT_SHARE: f64 = 0.4;

/// The seed of each simulated set of a training: separate seeds, so no set shares a unit with another, and none
/// with `eha evaluate`'s or `eha evaluate-rul`'s (docs/validation/identification.md, **Seeds**).
pub const SEEDS: PlanSeeds =
    PlanSeeds { training: 1, calibration: 2, healthy: 3, monitored: 4, plane: 5, drift: 6, conditions: 7 };

/// The seeds of a training's simulated sets ([`SEEDS`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlanSeeds {
    /// The training set's.
    pub training: u64,
    /// The calibration set's.
    pub calibration: u64,
    /// The healthy calibration units'.
    pub healthy: u64,
    /// The monitored units' of the mean-error table.
    pub monitored: u64,
    /// The plane correction's units'.
    pub plane: u64,
    /// The cross-talk's drifting units'.
    pub drift: u64,
    /// The conditions' model's cases (checks across the operating envelope).
    pub conditions: u64,
}

/// What a training simulates and fits: with the inputs ([`input_digests`](super::file::input_digests)) it
/// determines the estimator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingPlan {
    /// Training units (`--training`), each checked faulty and healthy.
    pub training: u64,
    /// Calibration units (`--calibration`).
    pub calibration: u64,
    /// Healthy calibration units, each checked twice (half the calibration units).
    pub healthy: u64,
    /// Monitored units of the mean-error table (`--bias-cases`).
    pub bias_cases: u64,
    /// Units per node of the plane correction (`--plane-units`).
    pub plane_units: u64,
    /// Units of the cross-talk measurement (`--cross-talk-cases`).
    pub cross_talk_cases: u64,
    /// Checks across the operating envelope the conditions' model is fitted on (0: none, every check taken as at
    /// the reference conditions).
    pub condition_cases: u64,
    /// Polynomial degree of the surrogate (`--surrogate-degree`).
    pub degree: u32,
    /// Probability that a fault is absent from a training or calibration unit ([`ABSENT_SHARE`]).
    pub absent_share: f64,
    /// Seeds of the simulated sets.
    pub seeds: PlanSeeds,
}

impl TrainingPlan {
    /// The plan of the shipped estimator: the default options.
    pub fn shipped() -> Self {
        TrainingPlan {
            training: DEFAULT_TRAINING as u64,
            calibration: DEFAULT_CALIBRATION as u64,
            healthy: (DEFAULT_CALIBRATION / 2) as u64,
            bias_cases: DEFAULT_BIAS_CASES,
            plane_units: DEFAULT_PLANE_UNITS as u64,
            cross_talk_cases: DEFAULT_CROSS_TALK_CASES as u64,
            condition_cases: super::DEFAULT_CONDITION_CASES as u64,
            degree: DEFAULT_DEGREE,
            absent_share: ABSENT_SHARE,
            seeds: SEEDS,
        }
    }

    /// The canonical text of the plan, hashed into an estimator's cache key.
    pub fn canonical(&self) -> String {
        let s = &self.seeds;
        format!(
            "train={} calib={} healthy={} bias={} plane={} cross={} conditions={} degree={} absent={} \
             seeds={},{},{},{},{},{},{} format={}",
            self.training,
            self.calibration,
            self.healthy,
            self.bias_cases,
            self.plane_units,
            self.cross_talk_cases,
            self.condition_cases,
            self.degree,
            self.absent_share,
            s.training,
            s.calibration,
            s.healthy,
            s.monitored,
            s.plane,
            s.drift,
            s.conditions,
            SURROGATE_FORMAT
        )
    }

    /// The plan's fields as `(option, value)`: the command-line option where there is one.
    pub fn fields(&self) -> Vec<(&'static str, String)> {
        let s = &self.seeds;
        vec![
            ("--training", self.training.to_string()),
            ("--calibration", self.calibration.to_string()),
            ("healthy calibration units", self.healthy.to_string()),
            ("--bias-cases", self.bias_cases.to_string()),
            ("--plane-units", self.plane_units.to_string()),
            ("--cross-talk-cases", self.cross_talk_cases.to_string()),
            ("--condition-cases", self.condition_cases.to_string()),
            ("--surrogate-degree", self.degree.to_string()),
            ("share of absent faults", self.absent_share.to_string()),
            ("training seed", s.training.to_string()),
            ("calibration seed", s.calibration.to_string()),
            ("healthy units' seed", s.healthy.to_string()),
            ("mean-error table's seed", s.monitored.to_string()),
            ("plane correction's seed", s.plane.to_string()),
            ("cross-talk's seed", s.drift.to_string()),
            ("conditions' seed", s.conditions.to_string()),
        ]
    }

    /// The options that give this plan, beyond the defaults (empty for the shipped plan), e.g. ` --training 600`.
    pub fn options(&self) -> String {
        let shipped = TrainingPlan::shipped().fields();
        self.fields()
            .into_iter()
            .zip(shipped)
            .filter(|((name, v), (_, d))| name.starts_with("--") && v != d)
            .map(|((name, v), _)| format!(" {name} {v}"))
            .collect()
    }

    /// The fields where `self` differs from `other` (the file's), as `--training 240 (the file's: 6000)`.
    pub fn differences(&self, other: &TrainingPlan) -> Vec<String> {
        self.fields()
            .into_iter()
            .zip(other.fields())
            .filter(|((_, a), (_, b))| a != b)
            .map(|((name, a), (_, b))| format!("{name} {a} (the file's: {b})"))
            .collect()
    }

    /// Simulated preflights of a training (each unit's check and baseline; the cross-talk's units three: a
    /// baseline, an early and a late check) and the identifications of its calibration. The plane correction and
    /// the cross-talk apply only to an estimator with a relative model, which is assumed here.
    pub fn work(&self) -> (u64, u64) {
        let plane = self.plane_units * (super::PLANE_AXES.0.len() * super::PLANE_AXES.1.len()) as u64;
        let preflights = 2 * (self.training + self.calibration + self.healthy + self.bias_cases + plane)
            + 3 * self.cross_talk_cases
            + 2 * (self.condition_cases + self.condition_cases / 8);
        // calibrate: each reference twice over the calibration units, the healthy reach over the units' baselines
        // and the healthy units' checks; then the mean-error table, the plane and the cross-talk's two checks.
        let identifications = 4 * self.calibration
            + self.calibration
            + 2 * self.healthy
            + self.bias_cases
            + plane
            + 2 * self.cross_talk_cases
            + 2 * (self.condition_cases / 8);
        (preflights, identifications)
    }
}

/// Mixed into the conditions' seed for the healthy units across the envelope (an eighth of the conditions' cases),
/// which measure how high a healthy unit's intervals reach there.
pub const HEALTHY_ACROSS_THE_ENVELOPE: u64 = 0x4EA1_7487;

/// The phase of a training that simulates preflights (the others fit and calibrate).
pub const SIMULATING: &str = "simulating preflights";

/// Where a training reports its progress: the preflights it simulated, and the phase it enters.
pub trait TrainingProgress: Sync {
    /// `n` more preflights simulated.
    fn preflights(&self, n: u64);
    /// A new phase begins ([`SIMULATING`] or the name of a fit or a calibration).
    fn phase(&self, name: &'static str);
}

/// A training step that failed, and why.
#[derive(Debug, thiserror::Error)]
#[error("{step}: {source}")]
pub struct TrainingError {
    /// The step (`simulating the training set`, `fitting the surrogate`, …).
    pub step: &'static str,
    /// Why.
    #[source]
    pub source: EstimationError,
}

/// Trains the estimator of `plan`: the simulations of its sets on the detailed model, the surrogate's fit (named
/// `key`, the caller's cache key of the plan and its inputs), the plane correction and the cross-talk when the plan
/// asks for them, and the calibrations. Deterministic for given inputs, whatever the thread pool.
pub fn train(
    plan: &TrainingPlan,
    key: String,
    nominal: &Params,
    tol: &Tolerances,
    pf: &Preflight,
    expected: &PreflightTraces,
    progress: &dyn TrainingProgress,
) -> Result<Estimator, TrainingError> {
    let at = |step: &'static str| move |source: EstimationError| TrainingError { step, source };
    let seeds = &plan.seeds;
    let case = || progress.preflights(2);
    let (n, absent) = (|v: u64| v as usize, plan.absent_share);
    let cases = simulate_cases(nominal, tol, pf, expected, n(plan.training), seeds.training, absent, &case)
        .map_err(at("simulating the training set"))?;
    let calib = simulate_cases(nominal, tol, pf, expected, n(plan.calibration), seeds.calibration, absent, &case)
        .map_err(at("simulating the calibration set"))?;
    // Healthy units checked twice (check and baseline): how high healthy intervals reach, for the alerts.
    let healthy = simulate_cases(nominal, tol, pf, expected, n(plan.healthy), seeds.healthy, 1.0, &case)
        .map_err(at("simulating the healthy calibration units"))?;
    let monitored = simulate_monitored_cases(nominal, tol, pf, expected, n(plan.bias_cases), seeds.monitored, &case)
        .map_err(at("simulating the monitored units of the bias table"))?;
    progress.phase("fitting the surrogate");
    let s = Surrogate::fit(&TrainingSet::from_cases(&cases), plan.degree, key).map_err(at("fitting the surrogate"))?;
    let mut est = Estimator::new(s).map_err(at("fitting the surrogate"))?;
    // The plane correction is of the relative model: a training set too small for one has none to correct.
    if plan.plane_units > 0 && est.has_relative() {
        progress.phase(SIMULATING);
        let plane = simulate_plane_cases(nominal, tol, pf, expected, n(plan.plane_units), seeds.plane, &case)
            .map_err(at("simulating the units of the plane correction"))?;
        progress.phase("measuring the plane correction");
        est = est.correct_plane(&plane).map_err(at("measuring the relative model's reading in the plane"))?;
    }
    let drift = if plan.cross_talk_cases > 0 && est.has_relative() {
        progress.phase(SIMULATING);
        let drift_case = || progress.preflights(3);
        crate::cross_talk::simulate_drift_cases(
            nominal,
            tol,
            pf,
            expected,
            n(plan.cross_talk_cases),
            seeds.drift,
            &drift_case,
        )
        .map_err(at("simulating the units of the cross-talk"))?
    } else {
        Vec::new()
    };
    progress.phase("calibrating the intervals and the healthy reach");
    let est = est.calibrate(&calib, &healthy).map_err(at("calibrating the intervals and the healthy reach"))?;
    progress.phase("measuring the mean error by level");
    let mut est = est.calibrate_bias(&monitored).map_err(at("measuring the estimates' mean error by level"))?;
    if !drift.is_empty() {
        progress.phase("measuring the cross-talk");
        est = est.calibrate_cross_talk(&drift).map_err(at("measuring the estimates' cross-talk"))?;
        for c in est.cross_talk().unwrap_or_default() {
            tracing::info!(fault = %c.fault, other = %c.other, slope = c.slope,
                correlation = c.correlation, units = c.cases, "cross-talk measured");
        }
    }
    if plan.condition_cases > 0 {
        progress.phase(SIMULATING);
        let operating = eha_model::Operating::default();
        let n_cond = n(plan.condition_cases);
        let cases = simulate_condition_cases(nominal, tol, pf, &operating, n_cond, seeds.conditions, absent, &case)
            .map_err(at("simulating the checks across the operating envelope"))?;
        let healthy_seed = seeds.conditions ^ HEALTHY_ACROSS_THE_ENVELOPE;
        let healthy = simulate_condition_cases(nominal, tol, pf, &operating, n_cond / 8, healthy_seed, 1.0, &case)
            .map_err(at("simulating healthy units across the operating envelope"))?;
        progress.phase("fitting the conditions' model");
        est = est.fit_conditions(&operating, &cases, &healthy).map_err(at("fitting the conditions' model"))?;
    }
    Ok(est)
}
