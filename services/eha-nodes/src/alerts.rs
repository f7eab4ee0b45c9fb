//! A unit's alert events and alerts, from its health reports: pure functions, no I/O.
//!
//! An **event** ([`AlertEvent`]) marks a change between two consecutive reports of a unit: of its alert level
//! (`raised` from `nominal`, `escalated`, `lowered`, `cleared` back to `nominal`) or, at the same level, of whether
//! its health is current (`stale`, `fresh`), or, at the same level and status, a jump in a fault's estimates at
//! this check (`level_break`). It is edge-triggered: a report that changes neither causes none, so a
//! subscriber gets each change once. An **alert** ([`AlertRecord`]) runs from the check that raised the unit from
//! `nominal` (its id) to the one that cleared it; an operator acknowledges or shelves it, and an escalation after
//! that opens it again, as alarm-management practice (ISA-18.2) has it.
//!
//! The node keeps each unit's [`AlertMark`] (the level, status and open alert its last stored report left) and
//! commits each event with the report that caused it, so a restart resumes the mark from the store and neither
//! repeats nor loses an event.

use eha_proto::{
    AlertAction, AlertActionKind, AlertChange, AlertEvent, AlertEventSummary, AlertLevel, AlertRecord, AlertState,
    HealthReport, UnitStatus,
};

/// What a unit's next event is relative to: the alert level and status of its last stored report, and its open
/// alert.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AlertMark {
    /// The unit's alert level.
    pub level: AlertLevel,
    /// How current its health is.
    pub status: UnitStatus,
    /// The open alert's id (the check that raised it), if any.
    pub open: Option<u64>,
}

impl AlertMark {
    /// The mark the unit's last stored report and last stored event leave (a unit never reported: `nominal`,
    /// `fresh`, no alert).
    pub fn resume(last_report: Option<&HealthReport>, last_event: Option<&AlertEvent>) -> AlertMark {
        let Some(r) = last_report else { return AlertMark::default() };
        let open = last_event.filter(|e| e.what.to != AlertLevel::Nominal && e.alert != 0).map(|e| e.alert);
        AlertMark { level: r.alert, status: r.freshness.status, open: open.filter(|_| r.alert != AlertLevel::Nominal) }
    }
}

/// The event `report` causes after `mark` (None: it changes nothing), and the mark it leaves.
pub fn transition(mark: AlertMark, report: &HealthReport) -> (Option<AlertEvent>, AlertMark) {
    let (from, to) = (mark.level, report.alert);
    let status = report.freshness.status;
    let change = if to != from {
        if from == AlertLevel::Nominal {
            AlertChange::Raised
        } else if to == AlertLevel::Nominal {
            AlertChange::Cleared
        } else if to > from {
            AlertChange::Escalated
        } else {
            AlertChange::Lowered
        }
    } else if status != mark.status {
        if status == UnitStatus::Fresh {
            AlertChange::Fresh
        } else {
            AlertChange::Stale
        }
    } else if report.level_breaks.iter().any(|b| b.check == report.check) {
        AlertChange::LevelBreak
    } else {
        return (None, mark);
    };
    let alert = match change {
        AlertChange::Raised => report.check,
        _ => mark.open.unwrap_or(0),
    };
    let open = match change {
        AlertChange::Raised => Some(report.check),
        AlertChange::Cleared => None,
        _ => mark.open,
    };
    let what = AlertEventSummary { change, from, to, status, check: report.check, time: report.time.clone() };
    let event = AlertEvent { unit: report.unit.clone(), alert, what, report: report.clone() };
    (Some(event), AlertMark { level: to, status, open })
}

/// An operator's action on an alert, with the unit's latest check when it was recorded (an escalation after it
/// opens the alert again).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct StoredAction {
    /// The action.
    #[serde(flatten)]
    pub action: AlertAction,
    /// The unit's latest check when it was recorded.
    pub after_check: u64,
}

/// The alerts that `events` (a unit's, in check order) and `actions` (per alert id, in the order recorded) make,
/// oldest first. Events of no alert (`stale` or `fresh` at `nominal`) belong to none.
pub fn alerts(events: &[AlertEvent], actions: &[(u64, StoredAction)]) -> Vec<AlertRecord> {
    let mut ids: Vec<u64> = events.iter().map(|e| e.alert).filter(|a| *a != 0).collect();
    ids.sort_unstable();
    ids.dedup();
    ids.into_iter()
        .filter_map(|id| {
            let mine: Vec<&AlertEvent> = events.iter().filter(|e| e.alert == id).collect();
            let first = mine.first()?;
            let last = mine.last()?;
            let acts: Vec<&StoredAction> = actions.iter().filter(|(a, _)| *a == id).map(|(_, s)| s).collect();
            // The latest rise (the raise or an escalation) against the latest action after it.
            let rose = mine
                .iter()
                .filter(|e| matches!(e.what.change, AlertChange::Raised | AlertChange::Escalated))
                .map(|e| e.what.check)
                .max()
                .unwrap_or(first.what.check);
            let cleared = last.what.change == AlertChange::Cleared;
            let state = if cleared {
                AlertState::Cleared
            } else {
                match acts.iter().rev().find(|a| a.after_check >= rose) {
                    Some(a) if a.action.action == AlertActionKind::Shelve => AlertState::Shelved,
                    Some(_) => AlertState::Acknowledged,
                    None => AlertState::Open,
                }
            };
            let latest = mine.iter().rev().find(|e| e.report.complete).unwrap_or(last);
            Some(AlertRecord {
                unit: first.unit.clone(),
                id,
                state,
                level: last.what.to,
                highest: mine.iter().map(|e| e.what.to).max().unwrap_or(last.what.to),
                raised: first.what.time.clone(),
                last_check: last.what.check,
                cleared_check: cleared.then_some(last.what.check),
                faults: latest
                    .report
                    .alerts
                    .iter()
                    .filter(|(_, a)| **a >= AlertLevel::Caution)
                    .map(|(f, _)| *f)
                    .collect(),
                events: mine.iter().map(|e| e.what.clone()).collect(),
                actions: acts.iter().map(|a| a.action.clone()).collect(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use eha_proto::Freshness;

    fn report(check: u64, alert: AlertLevel, status: UnitStatus) -> HealthReport {
        let json = serde_json::json!({
            "unit": "u1", "check": check, "cycle": check * 10, "time": format!("2026-12-21T00:00:{:02}Z", check % 60),
            "complete": status == UnitStatus::Fresh, "faults": {}, "alerts": {"spool_friction": alert},
            "health_index": 0.5, "alert": alert, "rul": null, "precursors": {}
        });
        let mut r: HealthReport = serde_json::from_value(json).unwrap();
        r.freshness = Freshness { status, ..Freshness::default() };
        r
    }

    fn run(reports: &[HealthReport]) -> Vec<AlertEvent> {
        let mut mark = AlertMark::default();
        let mut out = Vec::new();
        for r in reports {
            let (e, m) = transition(mark, r);
            mark = m;
            out.extend(e);
        }
        out
    }

    #[test]
    fn one_event_per_change_of_level_or_status_and_none_for_a_repeat() {
        use AlertLevel::*;
        let f = UnitStatus::Fresh;
        let seq = [
            report(1, Nominal, f),
            report(2, Nominal, f),
            report(3, Advisory, f),
            report(4, Advisory, f),
            report(5, Caution, f),
            report(6, Caution, UnitStatus::Stale),
            report(7, Caution, UnitStatus::Stale),
            report(8, Caution, f),
            report(9, Advisory, f),
            report(10, Nominal, f),
            report(11, Nominal, f),
            report(12, Warning, f),
        ];
        let events = run(&seq);
        let got: Vec<(u64, AlertChange, u64)> = events.iter().map(|e| (e.what.check, e.what.change, e.alert)).collect();
        use AlertChange as C;
        assert_eq!(
            got,
            vec![
                (3, C::Raised, 3),
                (5, C::Escalated, 3),
                (6, C::Stale, 3),
                (8, C::Fresh, 3),
                (9, C::Lowered, 3),
                (10, C::Cleared, 3),
                (12, C::Raised, 12),
            ]
        );
        // Resumed from the store after the last report and event: the same report again is no event.
        let mark = AlertMark::resume(seq.last(), events.last());
        assert_eq!(mark, AlertMark { level: Warning, status: f, open: Some(12) });
        assert!(transition(mark, &report(13, Warning, f)).0.is_none());
    }

    #[test]
    fn an_acknowledged_alert_opens_again_when_it_escalates_and_a_cleared_one_stays_cleared() {
        use AlertLevel::*;
        let f = UnitStatus::Fresh;
        let events =
            run(&[report(1, Advisory, f), report(2, Caution, f), report(3, Warning, f), report(4, Nominal, f)]);
        let ack = |after_check, action| StoredAction {
            action: AlertAction { action, by: "j.doe".into(), note: None, time: "t".into() },
            after_check,
        };
        let at = |n: usize, acts: &[(u64, StoredAction)]| alerts(&events[..n], acts)[0].state;
        assert_eq!(at(1, &[]), AlertState::Open);
        let acked = [(1, ack(1, AlertActionKind::Acknowledge))];
        assert_eq!(at(1, &acked), AlertState::Acknowledged);
        assert_eq!(at(2, &acked), AlertState::Open, "escalated after the acknowledgement");
        let shelved = [(1, ack(1, AlertActionKind::Acknowledge)), (1, ack(2, AlertActionKind::Shelve))];
        assert_eq!(at(2, &shelved), AlertState::Shelved);
        let all = alerts(&events, &shelved);
        assert_eq!(all.len(), 1);
        let a = &all[0];
        assert_eq!(
            (a.id, a.state, a.highest, a.level, a.cleared_check),
            (1, AlertState::Cleared, Warning, Nominal, Some(4))
        );
        assert_eq!(a.events.len(), 4);
        assert_eq!(a.actions.len(), 2);
    }
}

#[cfg(test)]
mod break_tests {
    use super::*;

    #[test]
    fn a_jump_at_the_same_alert_level_is_an_event_of_its_own_once() {
        let mut r: HealthReport = serde_json::from_value(serde_json::json!({
            "unit": "u1", "check": 7, "cycle": 70, "time": "t", "complete": true, "faults": {}, "alerts": {},
            "health_index": 0.5, "alert": "warning", "rul": null, "precursors": {},
            "level_breaks": [{"fault": "spool_friction", "check": 7, "cycle": 70, "jump": 0.3, "before": 0.4,
                              "after": 0.7, "provisional": true}]
        }))
        .unwrap();
        let mark = AlertMark { level: AlertLevel::Warning, status: UnitStatus::Fresh, open: Some(3) };
        let (e, m) = transition(mark, &r);
        let e = e.expect("an event");
        assert_eq!((e.what.change, e.alert), (AlertChange::LevelBreak, 3));
        assert_eq!(m, mark);
        // The next check still lists the break (confirmed), but it is not at this check: no event.
        r.check = 8;
        assert!(transition(m, &r).0.is_none());
    }
}
