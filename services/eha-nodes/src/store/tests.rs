//! The store's tests: writes and reads back, paging, reopening and schema upgrades, damaged rows, batches, the
//! directory lock, options and the size quota.

use super::lock::lock_dir;
use super::schema::{open_read_connection, open_write_connection};
use super::writer::{is_full, process_batch, Job, Op};
use super::*;
use crate::alerts::StoredAction;
use eha_proto::{AlertLevel, FaultEstimate, FaultName, HealthReport, HistoryQuery, MaintenanceRecord, Rul};
use rusqlite::{params, Connection};
use std::collections::BTreeMap;
use std::time::Duration;
use tokio::sync::oneshot;

/// A complete report of `unit`, check `check`, at second `sec` of a day, with values that depend on the check.
fn report(unit: &str, check: u64, sec: u32) -> HealthReport {
    let level = check as f64 / 1000.0 + 0.1 / 3.0;
    let faults: BTreeMap<FaultName, FaultEstimate> =
        FaultName::ALL.iter().map(|&n| (n, FaultEstimate { level, low: level * 0.9, high: level * 1.1 })).collect();
    let alerts = FaultName::ALL.iter().map(|&n| (n, AlertLevel::Nominal)).collect();
    let rul = check.is_multiple_of(2).then(|| Rul {
        cycles: 1234.5 + check as f64,
        low: 1000.25,
        high: if check.is_multiple_of(4) { None } else { Some(2000.0) },
        fault: FaultName::SpoolFriction,
        faults: BTreeMap::new(),
        at_limit: Vec::new(),
    });
    HealthReport {
        unit: unit.into(),
        check,
        cycle: check % 1_000_000 * 10,
        time: time(sec),
        complete: check % 5 != 3,
        reason: (check % 5 == 3).then(|| "no monitor telemetry".into()),
        faults,
        alerts,
        health_index: 1.0 - level,
        alert: AlertLevel::Nominal,
        rul_reason: rul.is_none().then(|| "not enough history".into()),
        rul,
        precursors: [("p1".to_owned(), 0.125), ("p2".to_owned(), -3.5e-7)].into_iter().collect(),
        reference: if check.is_multiple_of(3) {
            eha_proto::Reference::Baseline
        } else {
            eha_proto::Reference::Population
        },
        baseline_check: check.is_multiple_of(3).then_some(1),
        baseline_refused: None,
        level_breaks: Vec::new(),
        conditions: None,
        life: 0,
        freshness: match check % 5 == 3 {
            true => eha_proto::Freshness {
                status: eha_proto::UnitStatus::Stale,
                since: Some(time(0)),
                missing: vec!["monitor".into()],
            },
            false => eha_proto::Freshness::default(),
        },
    }
}

/// RFC 3339 UTC with milliseconds, `sec` seconds after 2024-05-01T10:00:00Z (sec < 3600).
fn time(sec: u32) -> String {
    format!("2024-05-01T10:{:02}:{:02}.000Z", sec / 60, sec % 60)
}

fn checks(reports: &[HealthReport]) -> Vec<u64> {
    reports.iter().map(|r| r.check).collect()
}

fn all() -> HistoryQuery {
    HistoryQuery::default()
}

#[tokio::test]
async fn appends_read_back_oldest_first_per_unit_with_resume_state() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    assert_eq!(store.path(), dir.path().join("health.sqlite"));
    let mut a = Vec::new();
    let mut b = Vec::new();
    for (i, &check) in [5u64, 1, 9, 3, 7].iter().enumerate() {
        let r = report("eha-a", check, check as u32);
        store.append(&r, Some(format!("{{\"a\":{i}}}"))).await.expect("append a");
        a.push(r);
        let r = report("eha-b", check * 2, check as u32);
        // Only some appends carry a trend: the last one saved must stay.
        let trend = (i < 3).then(|| format!("{{\"b\":{i}}}"));
        store.append(&r, trend).await.expect("append b");
        b.push(r);
    }
    a.sort_by_key(|r| r.check);
    b.sort_by_key(|r| r.check);
    assert_eq!(store.history("eha-a", &all()).expect("history a"), a);
    assert_eq!(store.history("eha-b", &all()).expect("history b"), b);
    assert!(store.history("eha-c", &all()).expect("history c").is_empty());
    assert_eq!(store.units().expect("units"), ["eha-a", "eha-b"]);

    // A second append of the same (unit, check) replaces the first.
    let mut again = report("eha-a", 3, 3);
    again.health_index = 0.25;
    again.alert = AlertLevel::Caution;
    store.append(&again, None).await.expect("replace");
    a[1] = again;
    assert_eq!(store.history("eha-a", &all()).expect("history a"), a);

    let resume = store.resume().expect("resume");
    assert_eq!(
        resume,
        [
            UnitResume {
                unit: "eha-a".into(),
                last_check: 9,
                reports: a,
                trend: Some("{\"a\":4}".into()),
                maintenance: vec![],
                damaged: vec![],
            },
            UnitResume {
                unit: "eha-b".into(),
                last_check: 18,
                reports: b,
                trend: Some("{\"b\":2}".into()),
                maintenance: vec![],
                damaged: vec![],
            },
        ]
    );
}

#[tokio::test]
async fn history_pages_read_a_page_at_a_time_and_name_the_next() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    for check in 1..=5 {
        store.append(&report("u", check, check as u32), None).await.expect("append");
    }
    let pages = |q: HistoryQuery| {
        let mut out = Vec::new();
        let mut q = Some(q);
        while let Some(query) = q {
            let page = store.history_page("u", &query).expect("page");
            out.push(checks(&page.reports));
            q = page.next;
        }
        out
    };
    let q = |p: &str| HistoryQuery::from_parameters(p).expect("query");
    assert_eq!(pages(q("limit=2")), vec![vec![1, 2], vec![3, 4], vec![5]]);
    assert_eq!(pages(q("limit=5")), vec![vec![1, 2, 3, 4, 5]]);
    assert_eq!(pages(q("last=3;limit=2")), vec![vec![3, 4], vec![5]], "the 3 most recent, paged");
    assert_eq!(pages(q("to_check=3;limit=3")), vec![vec![1, 2, 3]]);
    assert_eq!(pages(HistoryQuery::default()), vec![vec![1, 2, 3, 4, 5]]);
}

#[tokio::test]
async fn every_history_filter_selects_exactly_the_expected_checks() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    // Checks 1..=10 at seconds 10, 20, ... 100; another unit's reports must never show up.
    for check in (1..=10u64).rev() {
        store.append(&report("u", check, check as u32 * 10), None).await.expect("append");
        store.append(&report("other", check, check as u32 * 10), None).await.expect("append other");
    }
    let q = |from: Option<u64>, to: Option<u64>, since: Option<u32>, until: Option<u32>, last: Option<usize>| {
        HistoryQuery { from_check: from, to_check: to, since: since.map(time), until: until.map(time), last, ..all() }
    };
    let cases: Vec<(HistoryQuery, Vec<u64>)> = vec![
        (q(None, None, None, None, None), (1..=10).collect()),
        (q(Some(4), None, None, None, None), (4..=10).collect()),
        (q(None, Some(4), None, None, None), (1..=4).collect()),
        (q(Some(3), Some(6), None, None, None), (3..=6).collect()),
        (q(Some(6), Some(6), None, None, None), vec![6]),
        (q(Some(11), None, None, None, None), vec![]),
        (q(Some(u64::MAX), None, None, None, None), vec![]),
        (q(None, Some(u64::MAX), None, None, None), (1..=10).collect()),
        // Inclusive time bounds, and times between reports.
        (q(None, None, Some(30), None, None), (3..=10).collect()),
        (q(None, None, Some(31), None, None), (4..=10).collect()),
        (q(None, None, None, Some(70), None), (1..=7).collect()),
        (q(None, None, None, Some(69), None), (1..=6).collect()),
        (q(None, None, Some(25), Some(55), None), vec![3, 4, 5]),
        (q(None, None, Some(101), None, None), vec![]),
        // `last` keeps the most recent of the matches, returned oldest first.
        (q(None, None, None, None, Some(3)), vec![8, 9, 10]),
        (q(None, None, None, None, Some(0)), vec![]),
        (q(None, None, None, None, Some(50)), (1..=10).collect()),
        (q(None, None, None, None, Some(usize::MAX)), (1..=10).collect()),
        (q(Some(2), Some(8), Some(30), Some(70), Some(2)), vec![6, 7]),
        (q(None, Some(5), None, None, Some(2)), vec![4, 5]),
    ];
    for (query, expected) in cases {
        let got = store.history("u", &query).expect("history");
        assert_eq!(checks(&got), expected, "{query:?}");
        assert!(got.iter().all(|r| r.unit == "u" && query.matches(r.check, &r.time)), "{query:?}");
    }
}

#[tokio::test]
async fn everything_survives_reopening_and_last_check_never_decreases() {
    let dir = tempfile::tempdir().expect("tempdir");
    let written: Vec<HealthReport> = (1..=4).map(|c| report("eha-1", c, c as u32)).collect();
    {
        let store = Store::open(dir.path()).expect("open");
        for r in &written {
            store.append(r, Some(format!("trend {}", r.check))).await.expect("append");
        }
        store.record_check_started("eha-2", 7).await.expect("record");
    }
    {
        let store = Store::open(dir.path()).expect("reopen");
        assert_eq!(store.history("eha-1", &all()).expect("history"), written);
        assert_eq!(store.units().expect("units"), ["eha-1", "eha-2"]);
        let resume = store.resume().expect("resume");
        assert_eq!(
            resume,
            [
                UnitResume {
                    unit: "eha-1".into(),
                    last_check: 4,
                    reports: written.clone(),
                    trend: Some("trend 4".into()),
                    maintenance: vec![],
                    damaged: vec![],
                },
                UnitResume {
                    unit: "eha-2".into(),
                    last_check: 7,
                    reports: vec![],
                    trend: None,
                    maintenance: vec![],
                    damaged: vec![],
                },
            ]
        );
        // Lower ids keep the max; a started check above the reports raises it.
        store.record_check_started("eha-2", 5).await.expect("record 5");
        store.record_check_started("eha-1", 2).await.expect("record 2");
        store.record_check_started("eha-1", 6).await.expect("record 6");
        // An older report appended late does not lower it either.
        store.append(&report("eha-2", 3, 3), None).await.expect("append old");
    }
    let store = Store::open(dir.path()).expect("reopen again");
    let last: Vec<(String, u64)> =
        store.resume().expect("resume").into_iter().map(|u| (u.unit, u.last_check)).collect();
    assert_eq!(last, [("eha-1".to_owned(), 6), ("eha-2".to_owned(), 7)]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn concurrent_appends_all_land() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    let tasks: Vec<_> = (0..200u64)
        .map(|i| {
            let store = store.clone();
            tokio::spawn(async move {
                let unit = format!("eha-{}", i % 4);
                store.record_check_started(&unit, i + 1).await?;
                store.append(&report(&unit, i + 1, (i % 3600) as u32), Some(i.to_string())).await
            })
        })
        .collect();
    for t in tasks {
        t.await.expect("task").expect("append");
    }
    let resume = store.resume().expect("resume");
    assert_eq!(resume.iter().map(|u| u.reports.len()).sum::<usize>(), 200);
    let mut total = 0;
    for unit in store.units().expect("units") {
        let got = store.history(&unit, &all()).expect("history");
        assert!(got.windows(2).all(|w| w[0].check < w[1].check));
        total += got.len();
    }
    assert_eq!(total, 200);
}

fn maintenance(unit: &str, life: u32, after_check: u64) -> MaintenanceRecord {
    MaintenanceRecord {
        unit: unit.into(),
        life,
        action: if life % 2 == 1 {
            eha_proto::MaintenanceAction::Repair
        } else {
            eha_proto::MaintenanceAction::Replace
        },
        note: (life == 1).then(|| "WO 4711".to_owned()),
        after_check,
        time: format!("2026-12-15T10:00:0{life}.000Z"),
    }
}

#[tokio::test]
async fn maintenance_records_survive_a_reopen_and_a_life_is_recorded_once() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    store.append(&report("u1", 1, 1), None).await.expect("append");
    store.record_maintenance(&maintenance("u1", 1, 3)).await.expect("first");
    store.record_maintenance(&maintenance("u1", 2, 9)).await.expect("second");
    store.record_maintenance(&maintenance("u2", 1, 0)).await.expect("other unit");
    let again = store.record_maintenance(&maintenance("u1", 2, 12)).await;
    assert!(matches!(again, Err(StoreError::Sql(_))), "{again:?}");
    drop(store);
    let store = Store::open(dir.path()).expect("reopen");
    assert_eq!(store.maintenance("u1").expect("read"), vec![maintenance("u1", 1, 3), maintenance("u1", 2, 9)]);
    let resumed = store.resume().expect("resume");
    let u1 = resumed.iter().find(|u| u.unit == "u1").expect("u1");
    assert_eq!(u1.maintenance, vec![maintenance("u1", 1, 3), maintenance("u1", 2, 9)]);
    // The maintenance's check counts as started: ids after a restart stay above it.
    assert_eq!(u1.last_check, 9);
    let u2 = resumed.iter().find(|u| u.unit == "u2").expect("a unit with only a maintenance record");
    assert_eq!((u2.reports.len(), u2.maintenance.len()), (0, 1));
}

#[tokio::test]
async fn a_version_1_file_is_upgraded_in_place_and_keeps_its_reports() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    store.append(&report("u1", 1, 1), None).await.expect("append");
    let path = store.path().to_path_buf();
    drop(store);
    // What version 1 wrote: no maintenance table.
    let raw = Connection::open(&path).expect("raw");
    raw.execute_batch("DROP TABLE maintenance; UPDATE meta SET value = '1' WHERE key = 'schema_version'")
        .expect("downgrade");
    drop(raw);
    let store = Store::open(dir.path()).expect("a version-1 file opens");
    assert_eq!(store.history("u1", &HistoryQuery::default()).expect("history").len(), 1);
    store.record_maintenance(&maintenance("u1", 1, 1)).await.expect("the new table is there");
    let raw = Connection::open(&path).expect("raw");
    let v: String = raw.query_row("SELECT value FROM meta WHERE key = 'schema_version'", [], |r| r.get(0)).unwrap();
    assert_eq!(v, "3");
}

#[tokio::test]
async fn a_version_2_file_gets_the_alert_tables_and_an_event_is_stored_with_its_report() {
    use eha_proto::{AlertChange, AlertEvent, AlertLevel};
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    store.append(&report("u1", 1, 1), None).await.expect("append");
    let path = store.path().to_path_buf();
    drop(store);
    let raw = Connection::open(&path).expect("raw");
    raw.execute_batch(
        "DROP TABLE alert_events; DROP TABLE alert_actions; UPDATE meta SET value = '2' WHERE key = 'schema_version'",
    )
    .expect("downgrade");
    drop(raw);
    let store = Store::open(dir.path()).expect("a version-2 file opens");
    let r = report("u1", 2, 2);
    let what = eha_proto::AlertEventSummary {
        change: AlertChange::Raised,
        from: AlertLevel::Nominal,
        to: AlertLevel::Caution,
        status: eha_proto::UnitStatus::Fresh,
        check: 2,
        time: r.time.clone(),
    };
    let event = AlertEvent { unit: "u1".into(), alert: 2, what, report: r.clone() };
    store.append_with_event(&r, None, Some(&event)).await.expect("report and event");
    let action = StoredAction {
        action: eha_proto::AlertAction {
            action: eha_proto::AlertActionKind::Acknowledge,
            by: "j.doe".into(),
            note: Some("wo 7".into()),
            time: "t".into(),
        },
        after_check: 2,
    };
    store.record_alert_action("u1", 2, &action).await.expect("first action");
    store.record_alert_action("u1", 2, &action).await.expect("second action");
    drop(store);
    let store = Store::open(dir.path()).expect("reopen");
    assert_eq!(store.alert_events("u1", 10).expect("events"), vec![event.clone()]);
    assert_eq!(store.last_alert_event("u1").expect("last"), Some(event));
    assert_eq!(store.alert_actions("u1", 0).expect("actions"), vec![(2, action.clone()), (2, action)]);
    assert_eq!(store.alert_events("u2", 10).expect("another unit's"), vec![]);
}

#[test]
fn another_schema_version_or_an_uncreatable_directory_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = Store::open(dir.path()).expect("open").path().to_path_buf();
    let raw = Connection::open(&path).expect("raw");
    raw.execute("UPDATE meta SET value = '42' WHERE key = 'schema_version'", []).expect("update");
    drop(raw);
    let err = Store::open(dir.path()).expect_err("version 42 must be refused");
    assert!(matches!(&err, StoreError::SchemaVersion { found, expected: 3, .. } if found == "42"), "{err:?}");
    assert!(err.to_string().contains("42"), "{err}");

    // A regular file where a directory is needed.
    let file = dir.path().join("plain-file");
    std::fs::write(&file, b"x").expect("write");
    let bad = file.join("store");
    let err = Store::open(&bad).expect_err("a directory under a file cannot be created");
    assert!(matches!(&err, StoreError::Io { path, .. } if *path == bad), "{err:?}");
    assert!(err.to_string().contains(&bad.display().to_string()), "{err}");

    // A file that is not a database.
    let junk = dir.path().join("junk");
    std::fs::create_dir(&junk).expect("mkdir");
    std::fs::write(junk.join("health.sqlite"), vec![0x5a; 8192]).expect("write");
    let err = Store::open(&junk).expect_err("junk is not a database");
    assert!(matches!(&err, StoreError::Open { .. }), "{err:?}");
    assert!(err.to_string().contains(&junk.join("health.sqlite").display().to_string()), "{err}");
}

#[tokio::test]
async fn corrupt_rows_are_reported_with_unit_and_check() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    store.append(&report("eha-1", 1, 1), None).await.expect("append");
    let raw = Connection::open(store.path()).expect("raw");
    raw.execute(
        "INSERT INTO reports (unit, check_id, cycle, time, complete, json) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
        params!["eha-1", 2, 20, time(2), true, "{\"unit\": \"eha-1\", \"check\": 2, trunc"],
    )
    .expect("insert bad json");
    let err = store.history("eha-1", &all()).expect_err("bad JSON");
    assert!(matches!(&err, StoreError::Corrupt { unit, check: 2, .. } if unit == "eha-1"), "{err:?}");
    assert!(err.to_string().contains("eha-1") && err.to_string().contains(" 2 "), "{err}");
    // resume() skips the row and names it instead of failing.
    let resumed = store.resume().expect("resume with a corrupt row");
    assert_eq!(resumed[0].damaged.len(), 1, "{resumed:?}");
    assert!(resumed[0].damaged[0].contains("stored report 2 of unit `eha-1`"), "{resumed:?}");
    // Rows outside the query are not read.
    let one = HistoryQuery { to_check: Some(1), ..all() };
    assert_eq!(checks(&store.history("eha-1", &one).expect("history to 1")), [1]);

    // Valid JSON of another check under check 3.
    let json = String::from_utf8(eha_proto::to_json(&report("eha-1", 4, 3))).expect("utf-8");
    raw.execute(
        "INSERT INTO reports (unit, check_id, cycle, time, complete, json) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
        params!["eha-1", 3, 40, time(3), true, json],
    )
    .expect("insert mismatched json");
    let q = HistoryQuery { from_check: Some(3), ..all() };
    let err = store.history("eha-1", &q).expect_err("mismatch");
    assert!(matches!(&err, StoreError::Corrupt { unit, check: 3, .. } if unit == "eha-1"), "{err:?}");
}

#[test]
fn the_journal_mode_is_wal() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    let raw = Connection::open(store.path()).expect("raw");
    let mode: String = raw.query_row("PRAGMA journal_mode", [], |r| r.get(0)).expect("pragma");
    assert_eq!(mode, "wal");
}

#[tokio::test]
async fn ids_beyond_i64_are_refused_naming_the_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    let big = i64::MAX as u64 + 1;
    let err = store.record_check_started("u", big).await.expect_err("check too large");
    assert!(matches!(err, StoreError::OutOfRange { field: "check", value } if value == big), "{err:?}");
    let err = store.append(&report("u", big, 1), None).await.expect_err("check too large");
    assert!(err.to_string().contains("`check`"), "{err}");
    let mut r = report("u", 1, 1);
    r.cycle = u64::MAX;
    let err = store.append(&r, None).await.expect_err("cycle too large");
    assert!(matches!(err, StoreError::OutOfRange { field: "cycle", .. }), "{err:?}");
    // The largest id is stored and read back.
    store.append(&report("u", i64::MAX as u64, 1), None).await.expect("max id");
    let q = HistoryQuery { from_check: Some(i64::MAX as u64), ..all() };
    assert_eq!(checks(&store.history("u", &q).expect("history")), [i64::MAX as u64]);
    assert!(store.units().expect("units") == ["u"]);
}

#[tokio::test]
async fn a_report_with_a_non_finite_number_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    let mut r = report("u", 1, 1);
    r.health_index = f64::NAN;
    let err = store.append(&r, None).await.expect_err("NaN is not JSON");
    assert!(matches!(&err, StoreError::Unencodable { unit, check: 1, .. } if unit == "u"), "{err:?}");
    assert!(store.units().expect("units").is_empty());
}

#[test]
fn one_failing_write_does_not_fail_the_others_of_its_batch() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join(FILE_NAME);
    let conn = open_write_connection(&path).expect("open");
    conn.execute_batch(
        "CREATE TRIGGER refuse_bad BEFORE INSERT ON reports WHEN NEW.unit = 'bad'
         BEGIN SELECT RAISE(ABORT, 'refused by test trigger'); END;",
    )
    .expect("trigger");
    let job = |unit: &str, check: u64| {
        let r = report(unit, check, 1);
        let op = Op::Append {
            unit: r.unit.clone(),
            check: check as i64,
            cycle: r.cycle as i64,
            time: r.time.clone(),
            complete: r.complete,
            json: String::from_utf8(eha_proto::to_json(&r)).expect("utf-8"),
            trend: Some(format!("t{check}")),
            event: None,
        };
        let (reply, answer) = oneshot::channel();
        (Job { op, reply }, answer)
    };
    let (jobs, answers): (Vec<_>, Vec<_>) = [job("good", 1), job("bad", 2), job("good", 3)].into_iter().unzip();
    process_batch(&conn, &path, jobs, |_| {});
    let results: Vec<_> = answers.into_iter().map(|a| a.blocking_recv().expect("answered")).collect();
    assert!(results[0].is_ok() && results[2].is_ok(), "{results:?}");
    assert!(matches!(&results[1], Err(StoreError::Sql(e)) if e.to_string().contains("refused")), "{results:?}");
    let rows: Vec<(String, i64)> = conn
        .prepare("SELECT unit, check_id FROM reports ORDER BY unit, check_id")
        .expect("prepare")
        .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
        .expect("query")
        .collect::<Result<_, _>>()
        .expect("rows");
    assert_eq!(rows, [("good".to_owned(), 1), ("good".to_owned(), 3)]);
    // The failed write's units row was rolled back with it.
    let bad: i64 = conn.query_row("SELECT count(*) FROM units WHERE unit = 'bad'", [], |r| r.get(0)).expect("n");
    assert_eq!(bad, 0);
}

#[tokio::test]
async fn a_gone_writer_is_reported_as_closed() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join(FILE_NAME);
    drop(open_write_connection(&path).expect("open"));
    let (jobs, queue) = mpsc::channel(1);
    drop(queue);
    let read = Mutex::new(open_read_connection(&path).expect("read"));
    let health = Arc::new(Mutex::new(StoreHealth::new()));
    let _lock = lock_dir(dir.path(), &path).expect("lock");
    let inner = Inner { path, jobs: Some(jobs), read, health, writer: None, _lock };
    let store = Store { inner: Arc::new(inner) };
    assert!(matches!(store.record_check_started("u", 1).await, Err(StoreError::Closed)));
    assert!(matches!(store.append(&report("u", 1, 1), None).await, Err(StoreError::Closed)));
    assert!(matches!(store.set_max_bytes(None).await, Err(StoreError::Closed)));
    assert!(!store.health().writable, "{:?}", store.health());
}

#[tokio::test]
async fn a_second_open_is_refused_naming_the_holder_until_the_last_clone_is_gone() {
    let dir = tempfile::tempdir().expect("tempdir");
    let first = Store::open(dir.path()).expect("open");
    let lock_file = dir.path().join("health.lock");
    let identity = std::fs::read_to_string(&lock_file).expect("the lock file names its holder");
    let pid = format!("pid {} on host ", std::process::id());
    assert!(identity.starts_with(&pid) && identity.contains(" since 20"), "{identity}");

    let err = Store::open(dir.path()).expect_err("the directory is locked");
    match &err {
        StoreError::Locked { path, holder } => {
            assert_eq!(path, first.path());
            assert_eq!(holder, identity.trim());
        }
        other => panic!("{other:?}"),
    }
    let message = err.to_string();
    assert!(message.contains(&first.path().display().to_string()), "{message}");
    assert!(message.contains("in use by another prognostics node (pid "), "{message}");
    // A refused open leaves the holder's identity in place.
    assert_eq!(std::fs::read_to_string(&lock_file).expect("read"), identity);

    // A clone holds the lock as well.
    let second = first.clone();
    drop(first);
    let err = Store::open_with(dir.path(), &StoreOptions::default()).expect_err("a clone is still alive");
    assert!(matches!(err, StoreError::Locked { .. }), "{err:?}");

    // A write whose caller stopped waiting, still queued when the last clone goes: dropping the store commits
    // it before the lock is released.
    let queued = report("u", 1, 1);
    let _ = tokio::time::timeout(Duration::ZERO, second.append(&queued, None)).await;
    drop(second);
    let third = Store::open(dir.path()).expect("the lock is free once the last clone is dropped");
    assert_eq!(third.history("u", &all()).expect("history"), [queued]);
    let identity = std::fs::read_to_string(&lock_file).expect("read");
    assert!(identity.starts_with(&pid), "the new holder wrote its identity: {identity}");
}

#[tokio::test]
async fn options_out_of_range_are_refused_naming_the_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    let not_created = dir.path().join("never");
    let err = Store::open_with(&not_created, &StoreOptions { queue_capacity: 0, max_bytes: None })
        .expect_err("an empty queue");
    assert!(matches!(err, StoreError::Options { field: "queue_capacity", .. }), "{err:?}");
    assert!(err.to_string().contains("`queue_capacity`"), "{err}");
    let err = Store::open_with(&not_created, &StoreOptions { queue_capacity: usize::MAX, max_bytes: None })
        .expect_err("a queue beyond tokio's largest");
    assert!(matches!(err, StoreError::Options { field: "queue_capacity", .. }), "{err:?}");
    let small = StoreOptions { max_bytes: Some(MIN_MAX_BYTES - 1), ..StoreOptions::default() };
    let err = Store::open_with(&not_created, &small).expect_err("a quota below 64 KiB");
    assert!(matches!(err, StoreError::Options { field: "max_bytes", .. }), "{err:?}");
    assert!(err.to_string().contains("`max_bytes`"), "{err}");
    assert!(!not_created.exists(), "options are checked before anything is created");
    assert_eq!(StoreOptions::default(), StoreOptions { queue_capacity: 1024, max_bytes: None });

    let store = Store::open_with(dir.path(), &StoreOptions { queue_capacity: 1, max_bytes: Some(MIN_MAX_BYTES) })
        .expect("the smallest values are valid");
    let err = store.set_max_bytes(Some(1000)).await.expect_err("a quota below 64 KiB");
    assert!(matches!(err, StoreError::Options { field: "max_bytes", .. }), "{err:?}");
    store.append(&report("u", 1, 1), None).await.expect("append within the smallest quota");
    assert_eq!(store.health(), StoreHealth { writable: true, last_error: None, failed_writes: 0 });
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn with_a_queue_of_one_200_concurrent_appends_all_land() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open_with(dir.path(), &StoreOptions { queue_capacity: 1, max_bytes: None }).expect("open");
    let tasks: Vec<_> = (0..200u64)
        .map(|i| {
            let store = store.clone();
            tokio::spawn(async move {
                let r = report(&format!("eha-{}", i % 4), i + 1, (i % 3600) as u32);
                store.append(&r, Some(i.to_string())).await.map(|()| r)
            })
        })
        .collect();
    let mut written = Vec::new();
    for t in tasks {
        written.push(t.await.expect("task").expect("append"));
    }
    let mut read = Vec::new();
    for unit in store.units().expect("units") {
        read.extend(store.history(&unit, &all()).expect("history"));
    }
    written.sort_by(|a, b| (&a.unit, a.check).cmp(&(&b.unit, b.check)));
    assert_eq!(read, written);
    assert_eq!(store.resume().expect("resume").iter().map(|u| u.reports.len()).sum::<usize>(), 200);
    assert_eq!(store.health(), StoreHealth { writable: true, last_error: None, failed_writes: 0 });
}

#[tokio::test]
async fn a_full_quota_fails_whole_writes_keeps_reads_and_writing_resumes_when_it_is_raised() {
    const QUOTA: u64 = 1024 * 1024;
    let dir = tempfile::tempdir().expect("tempdir");
    let options = StoreOptions { max_bytes: Some(QUOTA), ..StoreOptions::default() };
    let store = Store::open_with(dir.path(), &options).expect("open");
    // Reports with a sizable reason: a few hundred exceed the quota.
    let big = |check: u64| {
        let mut r = report("u", check, (check % 3600) as u32);
        r.reason = Some(format!("{check} {}", "x".repeat(1500)));
        r
    };
    let mut stored = Vec::new();
    let mut refused = None;
    for check in 1..=5000u64 {
        match store.append(&big(check), Some(format!("trend {check}"))).await {
            Ok(()) => stored.push(big(check)),
            Err(StoreError::Full { path }) => {
                assert_eq!(path, store.path());
                refused = Some(check);
                break;
            }
            Err(e) => panic!("append {check}: {e}"),
        }
    }
    let refused = refused.expect("the quota is reached");
    assert!(stored.len() >= 100, "only {} reports fit", stored.len());
    let health = store.health();
    assert!(!health.writable && health.failed_writes == 1, "{health:?}");
    let last_error = health.last_error.expect("the failure is recorded");
    assert!(last_error.contains("is full (disk or `max_bytes` quota): nothing written"), "{last_error}");
    assert!(last_error.contains(&store.path().display().to_string()), "{last_error}");
    // The database stays within the quota.
    let raw = Connection::open(store.path()).expect("raw");
    let size: i64 = raw
        .query_row("SELECT page_count * page_size FROM pragma_page_count, pragma_page_size", [], |r| r.get(0))
        .expect("size");
    assert!(size as u64 <= QUOTA, "{size} bytes");

    // Reads still work, and see every acknowledged report and nothing of the refused one.
    assert_eq!(store.history("u", &all()).expect("history"), stored);
    let resumed = store.resume().expect("resume");
    assert_eq!(resumed[0].last_check, refused - 1);
    assert_eq!(resumed[0].trend, Some(format!("trend {}", refused - 1)));

    // Later writes are still attempted, and fail as long as there is no room.
    let (r0, r1, r2) = (big(refused), big(refused + 1), big(refused + 2));
    let again = tokio::join!(store.append(&r0, None), store.append(&r1, None), store.append(&r2, None));
    for result in [again.0, again.1, again.2] {
        assert!(matches!(result, Err(StoreError::Full { .. })), "{result:?}");
    }
    assert_eq!(store.health().failed_writes, 4);
    // The quota cannot be raised by opening the store again: the lock refuses it.
    let err = Store::open(dir.path()).expect_err("locked");
    assert!(matches!(err, StoreError::Locked { .. }), "{err:?}");

    store.set_max_bytes(None).await.expect("quota lifted");
    store.append(&big(refused), Some("after".into())).await.expect("there is room again");
    stored.push(big(refused));
    let health = store.health();
    assert!(health.writable && health.failed_writes == 4, "{health:?}");
    assert_eq!(health.last_error.as_deref(), Some(last_error.as_str()), "the last error is kept");
    assert_eq!(store.history("u", &all()).expect("history"), stored);
    drop(store);
    let store = Store::open(dir.path()).expect("reopen");
    assert_eq!(store.history("u", &all()).expect("history after reopening"), stored);
}

#[test]
fn full_disk_errors_are_recognised() {
    let sqlite = |code| rusqlite::Error::SqliteFailure(rusqlite::ffi::Error::new(code), None);
    assert!(is_full(&sqlite(rusqlite::ffi::SQLITE_FULL)));
    assert!(!is_full(&sqlite(rusqlite::ffi::SQLITE_CONSTRAINT)));
    assert!(!is_full(&sqlite(rusqlite::ffi::SQLITE_IOERR)));
    let enospc = std::io::Error::from(std::io::ErrorKind::StorageFull);
    assert!(is_full(&rusqlite::Error::ToSqlConversionFailure(Box::new(enospc))));
    let other = std::io::Error::from(std::io::ErrorKind::PermissionDenied);
    assert!(!is_full(&rusqlite::Error::ToSqlConversionFailure(Box::new(other))));
}

#[tokio::test]
async fn resume_skips_damaged_rows_naming_them_and_keeps_the_rest() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    let mut written: BTreeMap<&str, Vec<HealthReport>> = BTreeMap::new();
    for unit in ["eha-a", "eha-b", "eha-c"] {
        for check in [1u64, 2, 3, 4] {
            let r = report(unit, check, check as u32);
            store.append(&r, Some(format!("{unit} {check}"))).await.expect("append");
            written.entry(unit).or_default().push(r);
        }
        store.record_maintenance(&maintenance(unit, 1, 2)).await.expect("maintenance 1");
        store.record_maintenance(&maintenance(unit, 2, 3)).await.expect("maintenance 2");
    }
    store.append(&report("eha-c", 5, 5), None).await.expect("append");
    let raw = Connection::open(store.path()).expect("raw");
    raw.execute_batch(
        "UPDATE reports SET json = '{\"unit\": \"eha-a\", trunc' WHERE unit = 'eha-a' AND check_id = 2;
         UPDATE maintenance SET json = 'not json' WHERE unit = 'eha-a' AND life = 1;
         UPDATE units SET last_check = -3 WHERE unit = 'eha-c';
         UPDATE reports SET complete = 'yes' WHERE unit = 'eha-c' AND check_id = 5;",
    )
    .expect("damage");

    let resumed = store.resume().expect("a damaged row does not fail resume");
    assert_eq!(resumed.iter().map(|u| u.unit.as_str()).collect::<Vec<_>>(), ["eha-a", "eha-b", "eha-c"]);

    // Unit A: every other report and maintenance, and the damaged rows named as history and maintenance name
    // them.
    let a = &resumed[0];
    let mut a_reports = written["eha-a"].clone();
    a_reports.remove(1);
    assert_eq!(a.reports, a_reports);
    assert_eq!(a.maintenance, [maintenance("eha-a", 2, 3)]);
    assert_eq!((a.last_check, a.trend.as_deref()), (4, Some("eha-a 4")));
    let two = HistoryQuery { from_check: Some(2), to_check: Some(2), ..all() };
    let history_error = store.history("eha-a", &two).expect_err("history still refuses the corrupt row");
    assert!(matches!(&history_error, StoreError::Corrupt { unit, check: 2, .. } if unit == "eha-a"));
    let maintenance_error = store.maintenance("eha-a").expect_err("maintenance refuses the corrupt row");
    assert!(
        matches!(&maintenance_error, StoreError::CorruptMaintenance { unit, life: 1, .. } if unit == "eha-a"),
        "{maintenance_error:?}"
    );
    assert_eq!(a.damaged, [history_error.to_string(), maintenance_error.to_string()]);
    assert!(a.damaged[0].contains("stored report 2 of unit `eha-a` is corrupt"), "{:?}", a.damaged);
    assert!(a.damaged[1].contains("maintenance of life 1 of unit `eha-a` is corrupt"), "{:?}", a.damaged);

    // Unit B is intact.
    assert_eq!(
        resumed[1],
        UnitResume {
            unit: "eha-b".into(),
            last_check: 4,
            reports: written["eha-b"].clone(),
            trend: Some("eha-b 4".into()),
            maintenance: vec![maintenance("eha-b", 1, 2), maintenance("eha-b", 2, 3)],
            damaged: vec![],
        }
    );

    // Unit C: its units row is unreadable, so its last check comes from its reports, the damaged one included
    // (its check id was used).
    let c = &resumed[2];
    assert_eq!(c.reports, written["eha-c"]);
    assert_eq!(c.last_check, 5);
    assert_eq!(c.damaged.len(), 2, "{:?}", c.damaged);
    assert!(c.damaged[0].contains("units row of unit `eha-c`") && c.damaged[0].contains("negative last_check -3"));
    assert!(c.damaged[1].contains("stored report 5 of unit `eha-c` is corrupt: complete column"), "{:?}", c.damaged);
}
