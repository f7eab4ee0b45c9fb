//! The fleet as the dashboard shows it: one row per unit from its latest health report, sorted by urgency. Pure:
//! the caller says when a report was received; the number of units is bounded by the dashboard's configuration.

use eha_proto::{AlertEvent, AlertLevel, HealthReport, LevelBreak, UnitStatus};
use serde::Serialize;
use std::cmp::Ordering;
use std::collections::BTreeMap;

/// A report in one line, as the operator tools print it (`eha watch`, `eha history`, the demo): unit, check, cycle,
/// then the health index, the alert and the two largest faults with their intervals, or why it is incomplete.
pub fn health_line(r: &HealthReport) -> String {
    if !r.complete {
        let f = &r.freshness;
        let status = match f.status {
            UnitStatus::Fresh => String::new(),
            s => format!(
                " {} since {}{}",
                s.as_str().to_uppercase(),
                f.since.as_deref().unwrap_or("never checked"),
                if f.missing.is_empty() { String::new() } else { format!(", missing {}", f.missing.join(" ")) }
            ),
        };
        return format!(
            "{:4} check {:>4} cycle {:>5}  INCOMPLETE{status}: {}",
            r.unit,
            r.check,
            r.cycle,
            r.reason.as_deref().unwrap_or("")
        );
    }
    let mut worst: Vec<(&eha_proto::FaultName, &eha_proto::FaultEstimate)> = r.faults.iter().collect();
    worst.sort_by(|a, b| b.1.level.total_cmp(&a.1.level));
    let top: Vec<String> =
        worst.iter().take(2).map(|(n, e)| format!("{n} {:.2} [{:.2},{:.2}]", e.level, e.low, e.high)).collect();
    format!(
        "{:4} check {:>4} cycle {:>5}  health {:.2}  {:8}  {}",
        r.unit,
        r.check,
        r.cycle,
        r.health_index,
        r.alert,
        top.join("; ")
    )
}

/// Faults at or above this severity are listed in a row's `top_faults`.
const TOP_FAULT_MIN_LEVEL: f64 = 0.05;
/// At most this many faults in a row's `top_faults`.
const TOP_FAULTS: usize = 3;

/// A unit's remaining life in a row, flight cycles.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RowRul {
    /// Median, flight cycles.
    pub cycles: f64,
    /// Lower end of the 90 % interval, flight cycles.
    pub low: f64,
    /// Upper end of the 90 % interval, flight cycles (null: beyond the prediction horizon).
    pub high: Option<f64>,
    /// The fault that drives it.
    pub fault: String,
}

/// One fault's estimate in a row.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TopFault {
    /// The fault's public name.
    pub fault: String,
    /// Estimated severity.
    pub level: f64,
    /// Lower end of the 95 % interval, severity.
    pub low: f64,
    /// Upper end of the 95 % interval, severity.
    pub high: f64,
}

/// The latest alert event of a unit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OpenAlert {
    /// The alert's id (the check that raised it).
    pub id: u64,
    /// What the event changed (`raised`, `escalated`, ...).
    pub change: String,
    /// The unit's level after it.
    pub to: AlertLevel,
}

/// One unit's row of the fleet table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// Unit id.
    pub unit: String,
    /// Check id of the latest report.
    pub check: u64,
    /// Flight cycle of the latest report.
    pub cycle: u64,
    /// The report's time, RFC 3339 UTC.
    pub time: String,
    /// Whether the latest check was complete.
    pub complete: bool,
    /// How current the unit's health is.
    pub status: UnitStatus,
    /// The unit's alert.
    pub alert: AlertLevel,
    /// 1 new, 0 at the maintenance limit.
    pub health_index: f64,
    /// Remaining life, when the report has one.
    pub rul: Option<RowRul>,
    /// Why it has none.
    pub rul_reason: Option<String>,
    /// The most developed faults, highest first.
    pub top_faults: Vec<TopFault>,
    /// The report's changes of level.
    pub level_breaks: Vec<LevelBreak>,
    /// The latest alert event seen for the unit.
    pub open_alert: Option<OpenAlert>,
    /// When the dashboard received the report, milliseconds since the Unix epoch.
    pub received_ms: u64,
}

impl Row {
    /// The row of `report`, received at `received_ms` (ms since the Unix epoch).
    pub fn of(report: &HealthReport, received_ms: u64) -> Row {
        let mut top: Vec<TopFault> = report
            .faults
            .iter()
            .filter(|(_, e)| e.level >= TOP_FAULT_MIN_LEVEL)
            .map(|(f, e)| TopFault { fault: f.to_string(), level: e.level, low: e.low, high: e.high })
            .collect();
        top.sort_by(|a, b| b.level.total_cmp(&a.level).then_with(|| a.fault.cmp(&b.fault)));
        top.truncate(TOP_FAULTS);
        Row {
            unit: report.unit.clone(),
            check: report.check,
            cycle: report.cycle,
            time: report.time.clone(),
            complete: report.complete,
            status: report.freshness.status,
            alert: report.alert,
            health_index: report.health_index,
            rul: report.rul.as_ref().map(|r| RowRul {
                cycles: r.cycles,
                low: r.low,
                high: r.high,
                fault: r.fault.to_string(),
            }),
            rul_reason: report.rul_reason.clone(),
            top_faults: top,
            level_breaks: report.level_breaks.clone(),
            open_alert: None,
            received_ms,
        }
    }
}

/// Urgency order: the most severe alert first, then the shortest lower end of the remaining life (none last),
/// then the lowest health index, then the unit id.
pub fn urgency(a: &Row, b: &Row) -> Ordering {
    let low = |r: &Row| r.rul.as_ref().map_or(f64::INFINITY, |r| r.low);
    b.alert
        .cmp(&a.alert)
        .then_with(|| low(a).total_cmp(&low(b)))
        .then_with(|| a.health_index.total_cmp(&b.health_index))
        .then_with(|| a.unit.cmp(&b.unit))
}

/// What applying a message did.
#[derive(Debug, Clone, PartialEq)]
pub enum Applied {
    /// The unit's row, as it now is.
    Row(Box<Row>),
    /// An older report than the row's (a replay): nothing changed.
    Older,
    /// A new unit beyond the configured number of units: dropped.
    Full,
}

/// Every unit's row.
#[derive(Debug, Clone)]
pub struct FleetView {
    rows: BTreeMap<String, Row>,
    max_units: usize,
    dropped: u64,
}

impl FleetView {
    /// An empty view holding at most `max_units` units.
    pub fn new(max_units: usize) -> Self {
        FleetView { rows: BTreeMap::new(), max_units, dropped: 0 }
    }

    /// Reports of new units dropped because the view was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Takes a unit's report, received at `received_ms`: it replaces the unit's row unless it is older than it.
    pub fn apply_report(&mut self, report: &HealthReport, received_ms: u64) -> Applied {
        let mut row = Row::of(report, received_ms);
        match self.rows.get(&report.unit) {
            Some(old) if report.check < old.check => return Applied::Older,
            Some(old) => row.open_alert = old.open_alert.clone(),
            None if self.rows.len() >= self.max_units => {
                self.dropped += 1;
                return Applied::Full;
            }
            None => {}
        }
        self.rows.insert(row.unit.clone(), row.clone());
        Applied::Row(Box::new(row))
    }

    /// Takes an alert event: its report updates the row, and the event becomes the row's `open_alert` (none once
    /// the alert is cleared).
    pub fn apply_event(&mut self, event: &AlertEvent, received_ms: u64) -> Applied {
        let applied = match self.apply_report(&event.report, received_ms) {
            Applied::Older => match self.rows.get(&event.unit) {
                Some(r) => Applied::Row(Box::new(r.clone())),
                None => return Applied::Older,
            },
            other => other,
        };
        let Applied::Row(_) = applied else { return applied };
        let Some(row) = self.rows.get_mut(&event.unit) else { return applied };
        row.open_alert = (event.what.change != eha_proto::AlertChange::Cleared && event.alert > 0).then(|| OpenAlert {
            id: event.alert,
            change: event.what.change.as_str().to_owned(),
            to: event.what.to,
        });
        Applied::Row(Box::new(row.clone()))
    }

    /// The rows, most urgent first.
    pub fn sorted(&self) -> Vec<Row> {
        let mut rows: Vec<Row> = self.rows.values().cloned().collect();
        rows.sort_by(urgency);
        rows
    }

    /// The number of units.
    pub fn unit_count(&self) -> usize {
        self.rows.len()
    }

    /// Whether the view has a row for `unit`.
    pub fn knows(&self, unit: &str) -> bool {
        self.rows.contains_key(unit)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use eha_proto::{FaultEstimate, FaultName, Freshness, Reference, Rul};

    fn report(unit: &str, check: u64, alert: AlertLevel, hi: f64, rul_low: Option<f64>) -> HealthReport {
        let mut faults = BTreeMap::new();
        for (i, f) in FaultName::ALL.iter().enumerate() {
            let level = if i == 0 { 1.0 - hi } else { 0.01 };
            faults.insert(*f, FaultEstimate { level, low: level - 0.05, high: level + 0.05 });
        }
        HealthReport {
            unit: unit.into(),
            check,
            cycle: check * 10,
            time: "2026-12-21T05:00:00Z".into(),
            complete: true,
            reason: None,
            faults,
            alerts: BTreeMap::new(),
            health_index: hi,
            alert,
            rul: rul_low.map(|low| Rul {
                cycles: low + 20.0,
                low,
                high: None,
                fault: FaultName::ALL[0],
                faults: BTreeMap::new(),
                at_limit: Vec::new(),
            }),
            rul_reason: None,
            precursors: BTreeMap::new(),
            reference: Reference::Population,
            baseline_check: None,
            baseline_refused: None,
            level_breaks: Vec::new(),
            conditions: None,
            life: 0,
            freshness: Freshness::default(),
        }
    }

    #[test]
    fn rows_sort_by_alert_then_remaining_life_then_health_index_then_id() {
        let mut v = FleetView::new(10);
        v.apply_report(&report("a", 1, AlertLevel::Nominal, 0.9, None), 0);
        v.apply_report(&report("b", 1, AlertLevel::Caution, 0.7, Some(40.0)), 0);
        v.apply_report(&report("c", 1, AlertLevel::Caution, 0.8, Some(10.0)), 0);
        v.apply_report(&report("d", 1, AlertLevel::Nominal, 0.5, None), 0);
        v.apply_report(&report("e", 1, AlertLevel::Warning, 0.95, None), 0);
        v.apply_report(&report("f", 1, AlertLevel::Caution, 0.6, None), 0);
        let order: Vec<String> = v.sorted().into_iter().map(|r| r.unit).collect();
        assert_eq!(order, ["e", "c", "b", "f", "d", "a"]);
    }

    #[test]
    fn a_new_report_moves_its_unit_and_an_older_one_changes_nothing() {
        let mut v = FleetView::new(10);
        v.apply_report(&report("a", 5, AlertLevel::Nominal, 0.9, None), 0);
        v.apply_report(&report("b", 5, AlertLevel::Nominal, 0.8, None), 0);
        assert_eq!(v.sorted()[0].unit, "b");
        assert!(matches!(v.apply_report(&report("a", 6, AlertLevel::Warning, 0.2, Some(0.0)), 7), Applied::Row(_)));
        assert_eq!(v.sorted()[0].unit, "a");
        assert_eq!(v.sorted()[0].received_ms, 7);
        assert_eq!(v.apply_report(&report("a", 4, AlertLevel::Nominal, 0.9, None), 9), Applied::Older);
        assert_eq!(v.sorted()[0].check, 6);
    }

    #[test]
    fn units_beyond_the_bound_are_dropped_and_counted() {
        let mut v = FleetView::new(2);
        v.apply_report(&report("a", 1, AlertLevel::Nominal, 0.9, None), 0);
        v.apply_report(&report("b", 1, AlertLevel::Nominal, 0.9, None), 0);
        assert_eq!(v.apply_report(&report("c", 1, AlertLevel::Warning, 0.1, None), 0), Applied::Full);
        assert_eq!(v.dropped(), 1);
        assert!(!v.knows("c"));
        // A known unit still updates.
        assert!(matches!(v.apply_report(&report("a", 2, AlertLevel::Caution, 0.5, None), 0), Applied::Row(_)));
    }

    #[test]
    fn top_faults_are_the_developed_ones_highest_first() {
        let r = Row::of(&report("a", 1, AlertLevel::Caution, 0.6, None), 0);
        assert_eq!(r.top_faults.len(), 1);
        assert_eq!(r.top_faults[0].fault, FaultName::ALL[0].to_string());
        assert!((r.top_faults[0].level - 0.4).abs() < 1e-12);
    }
}
