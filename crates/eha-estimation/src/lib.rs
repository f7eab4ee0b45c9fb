//! Fault identification for the EHA from its preflight checks (paper sections 8-9, and beyond).
//!
//! - [`preflight`]: run a preflight sequence on a unit (detailed model) and on the monitoring model;
//! - [`precursors`]: the failure precursors of one preflight (FFT features, C, E(tau), and a few more);
//! - [`sensitivity`]: how each precursor responds to each fault against healthy scatter;
//! - [`maps`]: failure maps of the 15 fault pairs, their usability, and the paper's map-intersection method;
//! - [`estimator`]: the six-fault Bayesian estimator on a polynomial surrogate, and its file ([`estimator::file`]);
//! - [`alerts`]: alert levels from estimates and their intervals;
//!
//! Pure: no I/O, no clock. Parallel work uses rayon's pool.

pub mod alerts;
pub mod cross_talk;
pub mod error;
pub mod estimator;
pub mod maps;
pub mod precursors;
pub mod preflight;
pub mod sensitivity;

#[cfg(test)]
mod tests;

pub use error::{EstimationError, EstimatorFileError};
pub use precursors::Precursors;

use alerts::{Alert, AlertThresholds};
use estimator::{Estimator, LevelEstimate, Reference};

/// The outcome of identifying one preflight: the six estimates and their alerts.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Identification {
    /// Estimate of each fault, canonical order.
    pub estimate: [LevelEstimate; 6],
    /// Alert of each fault, canonical order.
    pub alerts: [Alert; 6],
    /// The unit's alert (the most severe).
    pub alert: Alert,
    /// What the estimates are relative to: the unit's own healthy baseline, or the population of healthy units.
    pub reference: Reference,
}

/// From precursors to estimates and alerts: the chain every consumer (CLI, prognostics node) runs. With the
/// unit's healthy `baseline` preflight the estimates are relative to it (see [`estimator`]), else to the
/// population.
pub fn identify(
    est: &Estimator,
    thresholds: &AlertThresholds,
    p: &Precursors,
    baseline: Option<&Precursors>,
) -> Result<Identification, EstimationError> {
    identify_at(est, thresholds, p, baseline, None)
}

/// As [`identify`], for a check (and its baseline) measured at the conditions `at` (None: the reference).
pub fn identify_at(
    est: &Estimator,
    thresholds: &AlertThresholds,
    p: &Precursors,
    baseline: Option<&Precursors>,
    at: Option<&estimator::At>,
) -> Result<Identification, EstimationError> {
    let (estimate, reference) = est.estimate_at(p, baseline, at)?;
    let alerts: [Alert; 6] = std::array::from_fn(|d| {
        thresholds.classify(&estimate[d], est.healthy_reach_at(eha_model::Fault::ALL[d], reference, at))
    });
    Ok(Identification { estimate, alerts, alert: AlertThresholds::unit(&alerts), reference })
}

/// Mixed into a seed for the sensor noise of a unit's acceptance preflight, so that it differs from the noise of a
/// check drawn from the same seed.
const ACCEPTANCE_NOISE: u64 = 0xACCE_97ED;

/// The precursors of `unit`'s acceptance preflight (the unit healthy, sensor noise from `seed`): the baseline that
/// later estimates of that unit can be relative to (see [`estimator`]).
pub fn acceptance_precursors(
    unit: &eha_model::Params,
    seed: u64,
    preflight: &eha_model::Preflight,
    expected: &preflight::PreflightTraces,
) -> Result<Precursors, EstimationError> {
    let traces = preflight::run_unit(unit, &eha_model::FaultLevels::NONE, seed ^ ACCEPTANCE_NOISE, preflight)?;
    precursors::compute(&traces, expected)
}

/// Highest upper bound of a resolvable fault's 95 % interval (against the population) for a check to become a
/// unit's baseline, severity, for the faults whose intervals on new units stay under it: just above how high healthy
/// units' intervals reach on those (unit-to-unit scatter), so that a new unit qualifies, yet low enough that a unit
/// already clearly worn is not taken as its own reference, which would hide that wear from every later estimate (see
/// docs/validation/identification.md).
pub const BASELINE_MAX_HIGH: f64 = 0.3;

/// The upper bound a resolvable fault's interval must stay under for a check to become a baseline, severity:
/// [`BASELINE_MAX_HIGH`], or how high healthy units' intervals reach against the population
/// ([`Estimator::healthy_reach`], the highest) for a fault whose intervals near zero are wider (the corner
/// rounding's: its first tenths move the slow ramp pairs the other way from jack friction, which the estimator
/// cannot resolve, so a little of each can cancel).
pub fn baseline_limit(est: &Estimator, fault: eha_model::Fault) -> f64 {
    BASELINE_MAX_HIGH.max(est.healthy_reach(fault, Reference::Population))
}

/// Whether an identification against the population (`id`) qualifies its check as the unit's baseline: the
/// estimator has a baseline-relative model, all six alerts are `nominal`, and every fault the checks resolve is
/// confidently small (interval upper bound at most its [`baseline_limit`]).
pub fn qualifies_as_baseline(est: &Estimator, id: &Identification) -> bool {
    est.has_relative()
        && id.reference == Reference::Population
        && id.alerts.iter().all(|a| *a == Alert::Nominal)
        && eha_model::Fault::ALL
            .iter()
            .filter(|f| est.identifiable(**f))
            .all(|f| id.estimate[f.index()].high <= baseline_limit(est, *f))
}

/// Gap between a fault's population and baseline-relative 95 % intervals beyond which the two disagree, severity.
pub const DISAGREEMENT_GAP: f64 = 0.05;

/// How far a unit's baseline is trusted by [`identify_checked`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BaselineTrust {
    /// Taken from a check that only *looked* healthy ([`qualifies_as_baseline`]): it may carry wear the population
    /// estimate missed, so every identification relative to it is cross-checked against the population.
    CrossChecked,
    /// Known healthy: the unit's acceptance preflight, or its first check when the operator states that the unit
    /// was new (or just overhauled) then. Not cross-checked: a unit whose own build reads as wear against the
    /// population (a new unit's intervals reach well above zero there) would otherwise lose the very reference that
    /// corrects that bias. Only a baseline the relative model cannot use at all is dropped.
    Asserted,
}

/// The identification the prognostics chain reports: relative to the unit's `baseline` when there is one and it
/// can be trusted, else against the population.
///
/// A baseline that already carried wear lies outside the relative model's training (healthy baselines) and can
/// explain a fault away; the population estimate cannot be fooled that way. So each identification relative to a
/// [`BaselineTrust::CrossChecked`] baseline is cross-checked: when, for a fault the checks resolve, the two 95 %
/// intervals are more than [`DISAGREEMENT_GAP`] apart, the baseline is distrusted and the population identification
/// is returned with `true` (the caller drops the baseline). A baseline the relative model cannot use at all (a
/// precursor missing from it, a non-finite value) is distrusted the same way, whatever its trust; only a failure of
/// the population identification is an error.
pub fn identify_checked(
    est: &Estimator,
    thresholds: &AlertThresholds,
    p: &Precursors,
    baseline: Option<(&Precursors, BaselineTrust)>,
) -> Result<(Identification, bool), EstimationError> {
    identify_checked_at(est, thresholds, p, baseline, None)
}

/// As [`identify_checked`], for a check (and its baseline) measured at the conditions `at` (None: the reference).
pub fn identify_checked_at(
    est: &Estimator,
    thresholds: &AlertThresholds,
    p: &Precursors,
    baseline: Option<(&Precursors, BaselineTrust)>,
    at: Option<&estimator::At>,
) -> Result<(Identification, bool), EstimationError> {
    let alone = at.map(|a| estimator::At { check: a.check, baseline: None });
    let population = identify_at(est, thresholds, p, None, alone.as_ref())?;
    let Some((b, trust)) = baseline.filter(|_| est.has_relative()) else { return Ok((population, false)) };
    let relative = match identify_at(est, thresholds, p, Some(b), at) {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!(error = %e, "baseline unusable: estimating against the population");
            return Ok((population, true));
        }
    };
    let disagree = trust == BaselineTrust::CrossChecked
        && eha_model::Fault::ALL.iter().filter(|f| est.identifiable(**f)).any(|f| {
            let (a, r) = (population.estimate[f.index()], relative.estimate[f.index()]);
            a.low > r.high + DISAGREEMENT_GAP || r.low > a.high + DISAGREEMENT_GAP
        });
    if disagree {
        tracing::debug!("baseline-relative estimates disagree with the population's: baseline distrusted");
        Ok((population, true))
    } else {
        Ok((relative, false))
    }
}
