//! The health report (JSON) and its parts: each fault's estimate, the remaining useful life per unit and per fault,
//! the changes of level, and how current the unit's health is.

use crate::{AlertLevel, FaultName, Reference};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;

/// One fault's estimate in a health report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FaultEstimate {
    /// Estimated severity in [0, 1].
    pub level: f64,
    /// Lower end of the 95 % interval.
    pub low: f64,
    /// Upper end of the 95 % interval.
    pub high: f64,
}

/// Remaining useful life of the unit, flight cycles from the check it is reported with: the earliest, draw by draw,
/// over the faults the checks resolve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rul {
    /// Point estimate (median), flight cycles.
    pub cycles: f64,
    /// Lower end of the 90 % interval, flight cycles.
    pub low: f64,
    /// Upper end of the 90 % interval, flight cycles; null when it lies beyond the prediction horizon.
    pub high: Option<f64>,
    /// The fault that drives it (the one with the earliest median).
    pub fault: FaultName,
    /// Each resolvable fault's own remaining life and how its trend was modelled.
    pub faults: BTreeMap<FaultName, FaultRul>,
    /// The faults at their maintenance limit: the upper end of the estimate's 95 % interval reaches it, so it cannot
    /// be excluded and the remaining life is 0 (`cycles` and `low` 0, `high` what the fault's trend still allows: the
    /// estimates read low near the top of the scale; 0 without a trend), whatever the trend's median says. Reports
    /// stored before this field existed read as none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub at_limit: Vec<FaultName>,
}

/// A change of level in a fault's estimates (a jump, not wear: a contamination event, damage), where the fault's
/// trend restarts: its remaining life is forecast from the estimates from `check` on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelBreak {
    /// The fault.
    pub fault: FaultName,
    /// The check of the first estimate at the new level.
    pub check: u64,
    /// Its flight cycle.
    pub cycle: u64,
    /// The change of level, severity (negative: the level fell).
    pub jump: f64,
    /// The level the estimates before it led to, at that check, severity.
    pub before: f64,
    /// The estimate at the check, severity.
    pub after: f64,
    /// True while no later check confirms it (it is the latest): the next check says whether the level stays
    /// (a break) or comes back (one disturbed check, then left out of the trend).
    pub provisional: bool,
}

/// One fault's remaining useful life within a [`Rul`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultRul {
    /// Median flight cycles until the level reaches 1; null when the fault is not trending there within the horizon.
    pub cycles: Option<f64>,
    /// Lower end of the 90 % interval (null as `cycles`).
    pub low: Option<f64>,
    /// Upper end of the 90 % interval; null when beyond the horizon.
    pub high: Option<f64>,
    /// Posterior weight of each degradation model (`stationary`, `linear`, `exponential`, `rate_change`), summing to 1.
    pub models: BTreeMap<String, f64>,
}

/// The operating conditions of a reported check, as measured, and whether the estimator is qualified there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckConditionsReport {
    /// Oil temperature, °C.
    pub oil_temperature_c: f64,
    /// Supply pressure as a fraction of the unit's nominal, dimensionless.
    pub supply_ratio: f64,
    /// Why the check is outside the estimator's operating envelope, if it is: its estimates are extrapolated, it
    /// raises no alert, and the trend leaves it out (the report's alert is the unit's last check's inside).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outside_envelope: Option<String>,
}

/// Prognostics -> everyone (`<prefix>/<unit>/health`, JSON): one report per preflight check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HealthReport {
    /// Unit id.
    pub unit: String,
    /// Check id.
    pub check: u64,
    /// The unit's flight cycle at the check.
    pub cycle: u64,
    /// Wall-clock time of the report, RFC 3339 UTC.
    pub time: String,
    /// False when the check lacked data; then `reason` says why, `faults` is empty, and `health_index` and
    /// `alert` are carried over from the unit's last complete check.
    pub complete: bool,
    /// Why the report is incomplete.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// All six faults (empty when incomplete).
    pub faults: BTreeMap<FaultName, FaultEstimate>,
    /// Alert of each fault.
    pub alerts: BTreeMap<FaultName, AlertLevel>,
    /// 1 = new, 0 = at the maintenance limit (1 minus the largest resolved fault level).
    pub health_index: f64,
    /// The unit's alert: the most severe of its faults' and its remaining life's.
    pub alert: AlertLevel,
    /// Remaining useful life, or null before there is enough history.
    pub rul: Option<Rul>,
    /// Why `rul` is null.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rul_reason: Option<String>,
    /// The precursors the estimate was computed from.
    pub precursors: BTreeMap<String, f64>,
    /// What the estimates are relative to: the unit's own healthy baseline check or the population of healthy
    /// units. Reports stored before this field existed read as `population`.
    #[serde(default)]
    pub reference: Reference,
    /// The check whose precursors are the unit's baseline, when it has one; a report whose `baseline_check` is its
    /// own `check` is the one that became the baseline.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline_check: Option<u64>,
    /// Why this check, which the unit's baseline policy would have made its baseline, was not: a resolvable fault
    /// reads above what healthy units reach against the population (a worn unit taken as its own reference would
    /// read its wear as zero from then on), or, under `first_healthy_check`, the check does not look healthy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline_refused: Option<String>,
    /// Each fault's latest change of level in the current trend segment, where its trend restarts. Reports stored
    /// before this field existed read as none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub level_breaks: Vec<LevelBreak>,
    /// The check's operating conditions, as the plant measured them. Reports stored before this field existed, and
    /// checks of a peer that sends none, read as null (taken at the reference conditions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conditions: Option<CheckConditionsReport>,
    /// The unit's life this check belongs to: 0 until the first recorded maintenance
    /// ([`MaintenanceRecord`](crate::MaintenanceRecord)), then the number of the last maintenance before the check.
    /// The trend and the remaining life use the reports of the current life only. Reports stored before this field
    /// existed read as 0.
    #[serde(default)]
    pub life: u32,
    /// How current the unit's health is (`status`, `since`, `missing`): a report of a unit the node cannot check
    /// says so, and its carried-over `health_index` is never presented as fresh. Reports stored before these fields
    /// existed read as `fresh`.
    #[serde(flatten)]
    pub freshness: Freshness,
}

/// Whether a unit's health is current ([`Freshness::status`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UnitStatus {
    /// The unit's last complete check is at most `stale_after_checks` checks old: its health and remaining life are
    /// current (an incomplete check now and then does not change that).
    #[default]
    Fresh,
    /// The unit is reachable but its last `stale_after_checks` checks (or more) were incomplete: its health and
    /// remaining life are those of its last complete check, at `since`.
    Stale,
    /// The unit cannot be checked: its liveliness token is gone (the plant is down, or cut off from this node), so
    /// no check is started; its health is that of its last complete check, at `since`.
    Unreachable,
}

impl UnitStatus {
    /// The public name (`fresh`, `stale`, `unreachable`).
    pub fn as_str(self) -> &'static str {
        match self {
            UnitStatus::Fresh => "fresh",
            UnitStatus::Stale => "stale",
            UnitStatus::Unreachable => "unreachable",
        }
    }
}

impl fmt::Display for UnitStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How current a unit's health is, in each [`HealthReport`] and in the [`FleetStatus`](crate::FleetStatus).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Freshness {
    /// `fresh`, `stale` or `unreachable`.
    #[serde(default)]
    pub status: UnitStatus,
    /// When not `fresh`: the time (RFC 3339 UTC) of the unit's last complete check, which the health index and the
    /// remaining life are from; null if it never had one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub since: Option<String>,
    /// The nodes whose part is missing (`plant`, `monitor`): in an incomplete check, or whose liveliness token is
    /// gone. Empty for a complete check.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub missing: Vec<String>,
}
