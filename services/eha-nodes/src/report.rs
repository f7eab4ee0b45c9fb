//! A complete check's health report from the chain's outputs: written once, for the prognostics node and for the
//! offline replay of recordings ([`replay_recordings`], `eha identify --recording`), so both give the same report.

use crate::config::FleetConfig;
use crate::wire;
use eha_estimation::alerts::AlertThresholds;
use eha_estimation::estimator::Estimator;
use eha_estimation::precursors::{self, Precursors};
use eha_estimation::preflight::PreflightTraces;
use eha_estimation::Identification;
use eha_model::{Fault, Params, Preflight};
use eha_prognostics::{Assessment, CheckRecord, Prognosis};
use eha_proto::{CheckConditionsReport, FaultEstimate, FaultRul, Freshness, HealthReport, LevelBreak, Rul};
use eha_recording::Recording;
use std::collections::BTreeMap;

/// Which check a report is of.
#[derive(Debug, Clone)]
pub struct Check<'a> {
    /// Unit id.
    pub unit: &'a str,
    /// Check id.
    pub check: u64,
    /// The unit's flight cycle at the check.
    pub cycle: u64,
    /// Lives (maintenances) of the unit before this check.
    pub life: u32,
    /// The report's time (RFC 3339 UTC).
    pub time: String,
    /// The check's measured conditions (None: a peer sent none), and why they are outside the estimator's envelope.
    pub conditions: Option<(eha_proto::Conditions, Option<String>)>,
}

/// The report of a complete check: its precursors `p`, the identification with the record the chain kept of it and
/// why it was refused as a baseline, and the unit's assessment after it.
pub fn complete(
    est: &Estimator,
    c: Check<'_>,
    p: &Precursors,
    (id, record, baseline_refused): (&Identification, &CheckRecord, Option<String>),
    assessment: &Assessment,
) -> HealthReport {
    let mut faults = BTreeMap::new();
    let mut worst: f64 = 0.0;
    for f in Fault::ALL {
        let e = id.estimate[f.index()];
        faults.insert(wire::fault_name(f), FaultEstimate { level: e.level, low: e.low, high: e.high });
        if est.identifiable_with(f, id.reference) {
            worst = worst.max(e.level);
        }
    }
    let mut report = HealthReport {
        unit: c.unit.to_owned(),
        check: c.check,
        cycle: c.cycle,
        time: c.time,
        complete: true,
        reason: None,
        faults,
        alerts: Fault::ALL
            .iter()
            .map(|f| (wire::fault_name(*f), wire::alert_level(assessment.alerts[f.index()])))
            .collect(),
        health_index: (1.0 - worst).clamp(0.0, 1.0),
        alert: wire::alert_level(assessment.alert),
        rul: None,
        rul_reason: None,
        precursors: p.names.iter().cloned().zip(p.values.iter().cloned()).collect(),
        reference: wire::reference_name(record.reference),
        baseline_check: record.baseline_check,
        baseline_refused,
        level_breaks: assessment
            .breaks
            .iter()
            .map(|b| LevelBreak {
                fault: wire::fault_name(b.fault),
                check: b.check,
                cycle: b.at.cycle as u64,
                jump: b.at.jump,
                before: b.at.before,
                after: b.at.after,
                provisional: b.at.provisional,
            })
            .collect(),
        conditions: c.conditions.map(|(m, outside_envelope)| CheckConditionsReport {
            oil_temperature_c: m.oil_temperature_c,
            supply_ratio: m.supply_ratio,
            outside_envelope,
        }),
        life: c.life,
        freshness: Freshness::default(),
    };
    remaining_life(&mut report, assessment);
    report
}

/// Fills the report's `rul` (or `rul_reason`) from the chain's assessment of the unit.
fn remaining_life(report: &mut HealthReport, assessment: &Assessment) {
    let outcome = match &assessment.life {
        Ok(o) => o,
        Err(e) => {
            tracing::warn!(unit = %report.unit, error = %e, "remaining life not computed");
            report.rul_reason = Some(format!("remaining life not computed: {e}"));
            return;
        }
    };
    let finite = |v: f64| v.is_finite().then_some(v);
    let mut per_fault = BTreeMap::new();
    for f in &outcome.faults {
        // The series are named after the model's faults.
        let Ok(fault) = f.name.parse::<Fault>() else { continue };
        per_fault.insert(
            wire::fault_name(fault),
            FaultRul {
                cycles: finite(f.life.median),
                low: finite(f.life.median).and(finite(f.life.low)),
                high: finite(f.life.median).and(finite(f.life.high)),
                models: f.life.models.iter().map(|(k, w)| (k.as_str().to_owned(), *w)).collect(),
            },
        );
    }
    match (&outcome.life, assessment.driver) {
        (Some(l), Some(driver)) => {
            report.rul = Some(Rul {
                cycles: l.median,
                low: l.low,
                high: finite(l.high),
                fault: wire::fault_name(driver),
                faults: per_fault,
                at_limit: assessment.at_limit.iter().map(|f| wire::fault_name(*f)).collect(),
            })
        }
        (Some(l), None) => report.rul_reason = Some(format!("remaining life driven by `{}`, not a fault", l.driver)),
        (None, _) => report.rul_reason = outcome.reason.clone(),
    }
}

/// A check's precursors from its plant and monitor responses, or why there are none (an error of the computation, or
/// a precursor that is not finite: the chain takes finite numbers only).
pub fn precursors_of(plant: &PreflightTraces, monitor: &PreflightTraces) -> Result<Precursors, String> {
    let p = precursors::compute(plant, monitor).map_err(|e| format!("precursors: {e}"))?;
    if let Some((name, v)) = p.names.iter().zip(&p.values).find(|(_, v)| !v.is_finite()) {
        return Err(format!("precursors: `{name}` = {v} is not finite"));
    }
    Ok(p)
}

/// A unit's recorded checks, in the order given, through the prognostics node's chain in memory (the fleet file's
/// baseline policy for `unit` and remaining-life settings, no baseline beforehand, no maintenance): each check's
/// report as the node gives it, or why the check could not be assessed. A recording without a monitor stream is
/// assessed against the monitoring model's responses to the definition, as the monitor node computes them.
pub fn replay_recordings(
    cfg: &FleetConfig,
    unit: &str,
    est: &Estimator,
    recordings: &[Recording],
) -> Vec<Result<HealthReport, String>> {
    let def = Preflight::default();
    let mut expected = None;
    let thresholds = AlertThresholds::default();
    let prognosis = Prognosis::new(est, &cfg.rul);
    let mut chain = eha_prognostics::Unit::new(cfg.baseline_policy(unit), None);
    recordings
        .iter()
        .map(|rec| {
            let m = &rec.manifest;
            rec.expect_unit(unit).map_err(|e| e.to_string())?;
            let monitor = match &rec.monitor {
                Some(m) => m,
                None => match &expected {
                    Some(e) => e,
                    None => expected.insert(
                        eha_estimation::preflight::run_monitor(&Params::nominal(), &def).map_err(|e| e.to_string())?,
                    ),
                },
            };
            let p = precursors_of(&rec.plant, monitor)?;
            let measured = recorded_conditions(rec)?;
            let (step, assessment) = chain
                .check_at(
                    est,
                    &thresholds,
                    &prognosis,
                    &p,
                    (m.check, m.cycle, 0),
                    false,
                    measured.map(wire::conditions),
                )
                .map_err(|e| format!("identification: {e}"))?;
            let time = m.recorded_at.clone().unwrap_or_default();
            let conditions = measured.map(|c| (c, step.outside_envelope.clone()));
            let c = Check { unit, check: m.check, cycle: m.cycle, life: 0, time, conditions };
            Ok(complete(est, c, &p, (&step.id, &step.record, step.baseline_refused.clone()), &assessment))
        })
        .collect()
}

/// A recording's measured conditions (`manifest.conditions`: `{"oil_temperature_c", "supply_ratio"}`, or null for
/// none, read as the reference conditions), or why they cannot be read.
pub fn recorded_conditions(rec: &Recording) -> Result<Option<eha_proto::Conditions>, String> {
    let Some(v) = rec.manifest.conditions.as_ref().filter(|v| !v.is_null()) else { return Ok(None) };
    let c: eha_proto::Conditions =
        serde_json::from_value(v.clone()).map_err(|e| format!("manifest `conditions`: {e}"))?;
    c.check("conditions").map_err(|e| format!("manifest: {e}"))?;
    wire::conditions(c).validate().map_err(|e| format!("manifest `conditions`: {e}"))?;
    Ok(Some(c))
}
