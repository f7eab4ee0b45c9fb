//! Golden wire-format tests (a failure means a protocol bump, not a vector edit) and round-trip properties.

use crate::*;
use proptest::prelude::*;
use std::collections::BTreeMap;

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

#[test]
fn check_request_bytes_are_pinned() {
    let b = encode(&CheckRequest::new("u1", 17));
    // version 3 | string of 2 bytes "u1" | check 17 (varint)
    assert_eq!(hex(&b), "03027531".to_owned() + "11");
}

#[test]
fn telemetry_batch_bytes_are_pinned() {
    let m = TelemetryBatch {
        version: PROTOCOL_VERSION,
        unit: "u1".into(),
        check: 3,
        cycle: 300,
        conditions: Conditions { oil_temperature_c: 20.0, supply_ratio: 1.0 },
        segment: 1,
        segments: 7,
        seq: 2,
        batches: 4,
        t0: 0.5,
        dt: 0.0005,
        samples: vec![Sample { com: 0.005, cor: -0.1, xs: 1e-4, xj: 0.0 }],
    };
    assert_eq!(
        hex(&encode(&m)),
        // version 3 | "u1" | check 3 | cycle 300 | conditions 20 degC, supply 1 (f64 little-endian) | segment 1 of 7 |
        // batch 2 of 4 | t0 0.5 | dt 5e-4 | samples: a byte string of 16 bytes, 1 sample (com 0.005, cor -0.1, xs
        // 1e-4, xj 0; f32 little-endian)
        "03027531".to_owned()
            + "03"
            + "ac02"
            + "0000000000003440"
            + "000000000000f03f"
            + "0107"
            + "0204"
            + "000000000000e03f"
            + "fca9f1d24d62403f"
            + "10"
            + "0ad7a33b"
            + "cdccccbd"
            + "17b7d138"
            + "00000000"
    );
}

#[test]
fn a_batch_view_reads_the_same_bytes_in_place_and_refuses_partial_samples() {
    let m = TelemetryBatch {
        version: PROTOCOL_VERSION,
        unit: "u1".into(),
        check: 3,
        cycle: 300,
        conditions: Conditions { oil_temperature_c: -30.5, supply_ratio: 0.9 },
        segment: 1,
        segments: 7,
        seq: 2,
        batches: 4,
        t0: 0.5,
        dt: 0.0005,
        samples: vec![
            Sample { com: 0.005, cor: -0.1, xs: 1e-4, xj: 0.0 },
            Sample { com: 1.0, cor: 2.0, xs: 3.0, xj: 4.0 },
        ],
    };
    let bytes = encode(&m);
    let v: TelemetryBatchView<'_> = decode(&bytes).unwrap();
    assert_eq!((v.unit, v.check, v.cycle, v.segment, v.seq, v.batches), ("u1", 3, 300, 1, 2, 4));
    assert_eq!(v.samples.len(), 2);
    assert_eq!(v.samples.iter().collect::<Vec<_>>(), m.samples);
    assert_eq!(encode(&v), bytes, "the view encodes to the same bytes");
    // A byte string of 17 bytes is no whole number of samples.
    let mut bad = bytes[..bytes.len() - 33].to_vec();
    bad.push(17);
    bad.extend([0u8; 17]);
    let e = decode::<TelemetryBatchView<'_>>(&bad).unwrap_err().to_string();
    assert!(e.contains("samples"), "{e}");
    assert!(decode::<TelemetryBatch>(&bad).is_err());
}

#[test]
fn decode_rejects_trailing_bytes_other_versions_and_garbage() {
    let mut b = encode(&CheckRequest::new("u1", 1));
    b.push(0);
    assert!(matches!(decode::<CheckRequest>(&b), Err(ProtoError::TrailingBytes { rest: 1, .. })));
    let mut m = CheckRequest::new("u1", 1);
    m.version = 99;
    assert!(matches!(decode::<CheckRequest>(&encode(&m)), Err(ProtoError::Version { found: 99, .. })));
    assert!(matches!(decode::<TelemetryBatch>(&[0xff, 0xff, 0xff]), Err(ProtoError::Malformed(_))));
}

#[test]
fn maintenance_command_json_is_validated_by_field() {
    let c: MaintenanceCommand = from_json(br#"{"action": "replace", "note": "WO 4711: servovalve s/n 0815"}"#).unwrap();
    assert_eq!(c.validate().unwrap(), MaintenanceAction::Replace);
    let c: MaintenanceCommand = from_json(br#"{"action": "repair"}"#).unwrap();
    assert_eq!(c.validate().unwrap(), MaintenanceAction::Repair);
    assert_eq!(c, MaintenanceCommand::new(MaintenanceAction::Repair, None));
    let long = format!(r#"{{"action": "repair", "note": "{}"}}"#, "x".repeat(MAX_NOTE_BYTES + 1));
    let c: MaintenanceCommand = from_json(long.as_bytes()).unwrap();
    assert!(matches!(c.validate(), Err(ProtoError::Invalid { field, .. }) if field == "note"));
    let c: MaintenanceCommand = from_json(br#"{"action": "overhaul"}"#).unwrap();
    assert!(matches!(c.validate(), Err(ProtoError::Invalid { field, .. }) if field == "action"));
    for bad in [&br#"{"note": "no action"}"#[..], br#"{"action": "repair", "x": 1}"#] {
        let e = from_json::<MaintenanceCommand>(bad).unwrap_err().to_string();
        assert!(e.contains("`action`") || e.contains("`x`"), "{e}");
    }
    // A report stored before lives existed reads as life 0.
    let old = br#"{"unit": "u1", "check": 3, "cycle": 30, "time": "2026-12-15T10:00:00.000Z", "complete": true,
        "faults": {}, "alerts": {}, "health_index": 1.0, "alert": "nominal", "rul": null, "precursors": {}}"#;
    assert_eq!(from_json::<HealthReport>(old).unwrap().life, 0);
}

#[test]
fn fault_command_json_is_validated_by_field() {
    let c: FaultCommand = from_json(br#"{"set": {"torque_motor": 0.4}, "growth": {"jack_friction": 0.01}}"#).unwrap();
    c.validate().unwrap();
    let c: FaultCommand = from_json(br#"{"set": {"torque": 0.4}}"#).unwrap();
    assert!(matches!(c.validate(), Err(ProtoError::Invalid { field, .. }) if field == "set.torque"));
    let c: FaultCommand = from_json(br#"{"growth": {"torque_motor": 1.5}}"#).unwrap();
    assert!(matches!(c.validate(), Err(ProtoError::Invalid { field, .. }) if field == "growth.torque_motor"));
    assert!(matches!(from_json::<FaultCommand>(br#"{"sett": {}}"#), Err(ProtoError::Json(_))));
    assert!(matches!(from_json::<FaultCommand>(b"not json"), Err(ProtoError::Json(_))));
}

#[test]
fn conditions_are_pinned_and_refused_when_not_finite() {
    let m = CheckConditions::new("u1", 5, Conditions { oil_temperature_c: 20.0, supply_ratio: 1.0 });
    // version 3 | "u1" | check 5 | 20 degC | supply 1 (f64 little-endian)
    assert_eq!(hex(&encode(&m)), "03027531".to_owned() + "05" + "0000000000003440" + "000000000000f03f");
    assert_eq!(decode::<CheckConditions>(&encode(&m)).unwrap(), m);
    let bad = CheckConditions::new("u1", 5, Conditions { oil_temperature_c: f64::NAN, supply_ratio: 1.0 });
    let e = decode::<CheckConditions>(&encode(&bad)).unwrap_err().to_string();
    assert!(e.contains("conditions.oil_temperature_c"), "{e}");
    assert_eq!(keys::check_conditions("eha", "u1"), "eha/u1/check/conditions");
    assert_eq!(keys::unit_of("eha", "eha/u1/check/conditions").unwrap(), "u1");
}

#[test]
fn weather_in_a_fault_command_is_validated_by_field() {
    let c: FaultCommand = from_json(br#"{"conditions": {"oil_temperature_c": -30}}"#).unwrap();
    c.validate().unwrap();
    assert_eq!(c.conditions, Some(Weather::fixed(-30.0, 1.0)));
    let c: FaultCommand =
        from_json(br#"{"conditions": {"oil_temperature_c": 10, "daily_amplitude_k": 8, "spread_k": 3}}"#).unwrap();
    let w = c.conditions.unwrap();
    assert_eq!(w.extremes().0, 10.0 - 8.0 - 9.0);
    for (bad, field) in [
        (&br#"{"conditions": {"oil_temperature_c": 20, "spread_k": -1}}"#[..], "conditions.spread_k"),
        (br#"{"conditions": {"oil_temperature_c": 20, "cycles_per_day": 0}}"#, "conditions.cycles_per_day"),
        (br#"{"conditions": {"oil_temperature_c": 20, "supply_ratio": 0}}"#, "conditions.supply_ratio"),
    ] {
        let c: FaultCommand = from_json(bad).unwrap();
        assert!(matches!(c.validate(), Err(ProtoError::Invalid { field: f, .. }) if f == field), "{field}");
    }
    // Shapes serde refuses name their field too.
    for (bad, field) in [
        (&br#"{"conditions": {"oil_temp": 20}}"#[..], "oil_temp"),
        (br#"{"conditions": {"oil_temperature_c": "hot"}}"#, "conditions.oil_temperature_c"),
    ] {
        let e = from_json::<FaultCommand>(bad).unwrap_err();
        assert!(matches!(&e, ProtoError::Json(m) if m.contains(field)), "{e}");
    }
}

#[test]
fn keys_and_units() {
    assert_eq!(keys::telemetry("eha", "u1", keys::Source::Plant), "eha/u1/telemetry/plant");
    assert_eq!(keys::unit_of("eha", "eha/u7/health").unwrap(), "u7");
    assert!(keys::unit_of("eha", "other/u7/health").is_err());
    assert!(keys::validate_id("unit", "u*").is_err());
    assert!(keys::validate_id("unit", "").is_err());
    // The nodes' own chunks are no unit.
    assert!(keys::unit_of("eha", "eha/alive/unit/u1").is_err());
    assert!(keys::unit_of("eha", "eha/status/plant").is_err());
    assert_eq!(keys::unit_of_token("eha", &keys::unit_token("eha", "u3")).unwrap(), "u3");
    for bad in
        ["eha/alive/unit/u*", "eha/alive/unit/a/b", "eha/alive/node/plant", "other/alive/unit/u1", "eha/alive/unit/"]
    {
        assert!(keys::unit_of_token("eha", bad).is_err(), "{bad}");
    }
    assert_eq!(keys::status("eha", "prognostics"), "eha/status/prognostics");
}

proptest! {
    #[test]
    fn telemetry_round_trips(unit in "[a-z0-9_-]{1,8}", check in any::<u64>(), seq in any::<u32>(),
                             samples in proptest::collection::vec(proptest::array::uniform4(-1.0f32..1.0), 0..64)) {
        let m = TelemetryBatch {
            version: PROTOCOL_VERSION, unit, check, cycle: check / 2,
            conditions: Conditions { oil_temperature_c: -12.5, supply_ratio: 0.93 }, segment: 3, segments: 7, seq, batches: seq,
            t0: 1.25, dt: 5e-4,
            samples: samples.iter().map(|s| Sample { com: s[0], cor: s[1], xs: s[2], xj: s[3] }).collect(),
        };
        prop_assert_eq!(decode::<TelemetryBatch>(&encode(&m)).unwrap(), m);
    }

    #[test]
    fn check_request_round_trips(unit in "[A-Za-z0-9_-]{1,12}", check in any::<u64>()) {
        let m = CheckRequest::new(unit, check);
        prop_assert_eq!(decode::<CheckRequest>(&encode(&m)).unwrap(), m);
    }
}

#[test]
fn history_queries_parse_validate_and_round_trip() {
    let q = HistoryQuery::from_parameters("from_check=3;to_check=9;since=2026-12-13T10:00:00Z;last=2").unwrap();
    assert_eq!(q.from_check, Some(3));
    assert_eq!(q.to_check, Some(9));
    assert_eq!(q.since.as_deref(), Some("2026-12-13T10:00:00.000Z"), "normalised to the reports' format");
    assert_eq!(q.last, Some(2));
    assert_eq!(HistoryQuery::from_parameters(&q.to_parameters()).unwrap(), q);
    assert_eq!(HistoryQuery::from_parameters("").unwrap(), HistoryQuery::default());
    assert!(q.matches(3, "2026-12-13T10:00:00.000Z") && !q.matches(2, "2026-12-13T11:00:00.000Z"));
    assert!(!q.matches(5, "2026-12-13T09:59:59.999Z"));
    // Percent-encoded values (what URL-style clients send).
    let q = HistoryQuery::from_parameters("until=2026-12-13T10%3A00%3A00Z").unwrap();
    assert_eq!(q.until.as_deref(), Some("2026-12-13T10:00:00.000Z"));
    for (bad, field) in [
        ("from_chek=1", "from_chek"),
        ("last=-1", "last"),
        ("since=yesterday", "since"),
        ("from_check=1;from_check=2", "from_check"),
        ("from_check=9;to_check=3", "from_check"),
        ("since=2026-12-14T00:00:00Z;until=2026-12-13T00:00:00Z", "since"),
        ("until=%zz", "until"),
        ("limit=0", "limit"),
        ("limit=1001", "limit"),
    ] {
        let e = HistoryQuery::from_parameters(bad).unwrap_err().to_string();
        assert!(e.contains(field), "`{bad}`: {e}");
    }
}

#[test]
fn history_pages_continue_after_the_last_check_with_the_same_parameters() {
    let q = HistoryQuery::from_parameters("from_check=3;to_check=9;last=5;limit=2").unwrap();
    assert_eq!(q.page_size(), 2);
    assert_eq!(HistoryQuery::default().page_size(), HISTORY_PAGE_DEFAULT);
    let next = q.next_page(6).unwrap();
    assert_eq!(next.to_parameters(), "from_check=7;to_check=9;last=5;limit=2");
    assert!(q.next_page(9).is_none(), "past to_check: no next page");
    assert!(HistoryQuery::default().next_page(u64::MAX).is_none());
    let e = crate::to_json(&ErrorReply { error: "busy".into(), busy_check: Some(4) });
    assert_eq!(String::from_utf8(e).unwrap(), r#"{"error":"busy","busy_check":4}"#);
    assert_eq!(String::from_utf8(crate::to_json(&ErrorReply::new("x"))).unwrap(), r#"{"error":"x"}"#);
}

#[test]
fn a_report_with_a_rul_round_trips_through_json() {
    let mut faults = BTreeMap::new();
    faults.insert(
        FaultName::TorqueMotor,
        FaultRul { cycles: Some(41.0), low: Some(22.5), high: None, models: BTreeMap::from([("linear".into(), 1.0)]) },
    );
    let rul = Rul { cycles: 41.0, low: 22.5, high: None, fault: FaultName::TorqueMotor, faults, at_limit: Vec::new() };
    let text = String::from_utf8(crate::to_json(&rul)).unwrap();
    assert!(text.contains("\"high\":null"), "{text}");
    assert_eq!(crate::from_json::<Rul>(text.as_bytes()).unwrap(), rul);
}

/// The JSON of a report and of a fault state is the text it was when faults, alerts and references were strings:
/// field order, key order (by name) and spelling; a report stored before `status` existed reads as `fresh` and is
/// written back with only `"status":"fresh"` added at its end (no `since`, no `missing`).
#[test]
fn the_json_of_reports_and_fault_states_is_unchanged() {
    let report = r#"{"unit":"u1","check":7,"cycle":70,"time":"2026-12-20T10:00:00.000Z","complete":true,"faults":{"corner_radius":{"level":0.0,"low":0.0,"high":0.1},"filter_clogging":{"level":0.0,"low":0.0,"high":0.1},"jack_friction":{"level":0.0,"low":0.0,"high":0.1},"radial_clearance":{"level":0.0,"low":0.0,"high":0.1},"spool_friction":{"level":0.4,"low":0.3,"high":0.5},"torque_motor":{"level":0.0,"low":0.0,"high":0.1}},"alerts":{"corner_radius":"nominal","filter_clogging":"nominal","jack_friction":"nominal","radial_clearance":"nominal","spool_friction":"caution","torque_motor":"nominal"},"health_index":0.6,"alert":"caution","rul":{"cycles":41.0,"low":22.5,"high":null,"fault":"spool_friction","faults":{"spool_friction":{"cycles":41.0,"low":22.5,"high":null,"models":{"linear":1.0}},"torque_motor":{"cycles":null,"low":null,"high":null,"models":{"stationary":1.0}}}},"precursors":{"c_xs":1.0},"reference":"baseline","baseline_check":2,"life":1}"#;
    let r: HealthReport = from_json(report.as_bytes()).unwrap();
    assert_eq!(r.alert, AlertLevel::Caution);
    assert_eq!(r.alerts[&FaultName::SpoolFriction], AlertLevel::Caution);
    assert_eq!(r.reference, Reference::Baseline);
    assert_eq!(r.freshness, Freshness::default());
    let with_status = format!("{},\"status\":\"fresh\"}}", &report[..report.len() - 1]);
    assert_eq!(String::from_utf8(to_json(&r)).unwrap(), with_status);
    // A stale one keeps its `since` and `missing`.
    let stale = Freshness {
        status: UnitStatus::Stale,
        since: Some("2026-12-20T09:00:00.000Z".into()),
        missing: vec!["monitor".into()],
    };
    let r = HealthReport { freshness: stale.clone(), ..r };
    let text = String::from_utf8(to_json(&r)).unwrap();
    assert!(text.ends_with(r#","status":"stale","since":"2026-12-20T09:00:00.000Z","missing":["monitor"]}"#), "{text}");
    assert_eq!(from_json::<HealthReport>(text.as_bytes()).unwrap().freshness, stale);
    let state = r#"{"unit":"u1","cycle":3,"levels":{"corner_radius":0.0,"filter_clogging":0.0,"jack_friction":0.0,"radial_clearance":0.0,"spool_friction":0.2,"torque_motor":0.0},"growth":{"corner_radius":0.0,"filter_clogging":0.0,"jack_friction":0.0,"radial_clearance":0.0,"spool_friction":0.01,"torque_motor":0.0}}"#;
    let s: FaultState = from_json(state.as_bytes()).unwrap();
    assert_eq!(s.levels[&FaultName::SpoolFriction], 0.2);
    assert_eq!(String::from_utf8(to_json(&s)).unwrap(), state);
    // A name that is not a fault, or an alert level that does not exist, is refused.
    for bad in [
        report.replace("\"alert\":\"caution\"", "\"alert\":\"red\""),
        report.replace("\"corner_radius\":{", "\"corner\":{"),
    ] {
        assert!(from_json::<HealthReport>(bad.as_bytes()).is_err(), "{bad}");
    }
}

#[test]
fn node_and_unit_tokens_parse_back() {
    assert_eq!(keys::node_of_token("eha", &keys::node_token("eha", "monitor")).unwrap(), "monitor");
    assert_eq!(keys::unit_of_token("eha", &keys::unit_token("eha", "u7")).unwrap(), "u7");
    assert!(keys::node_of_token("eha", "eha/alive/unit/u7").is_err());
    assert!(keys::node_of_token("eha", "eha/alive/node/a/b").is_err());
    assert_eq!(String::from_utf8(ErrorReply::json("bad `x`")).unwrap(), r#"{"error":"bad `x`"}"#);
}
